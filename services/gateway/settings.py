"""Gateway settings: where the HTTP API listens."""

from __future__ import annotations

from typing import Annotated

from msgspec import Meta

from services.runtime import NodeSettings


class GatewaySettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    # Loopback by default: the API is for the operator's machine; expose it on purpose (a container, a tunnel).
    host: str = "127.0.0.1"
    port: Annotated[int, Meta(ge=1, le=65535)] = 8080
