"""The HTTP routes. Each area is one APIRouter, so configuration and a live view can be added beside these."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter, FastAPI

from services.gateway.core import HealthBook, registry


def health_routes(book: HealthBook) -> APIRouter:
    r = APIRouter()

    @r.get("/health")
    def health() -> dict[str, Any]:
        return book.snapshot(time.monotonic())

    @r.get("/topics")
    def topics() -> list[dict[str, Any]]:
        return registry()

    return r


def build_app(book: HealthBook) -> FastAPI:
    app = FastAPI(title="uavugv gateway", version="0.1.0")
    app.include_router(health_routes(book))
    return app
