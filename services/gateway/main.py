"""Gateway service: an HTTP API (FastAPI on uvicorn) over what the Zenoh network says about the system.

uvicorn runs in a thread of its own; the main thread runs the node's loop, which decodes statuses. Zenoh
callbacks only record (a liveliness event is one dict write under a lock), so HTTP never waits on Zenoh and
Zenoh never waits on HTTP.
"""

from __future__ import annotations

import logging
import threading
import time

import uvicorn
import zenoh

from services.gateway.core import HealthBook
from services.gateway.routes import build_app
from services.gateway.settings import GatewaySettings
from services.runtime import Node, load_settings

log = logging.getLogger("gateway")
ALIVE_KEYS = "uavugv/*/*/alive"
START_TIMEOUT_S = 10.0


def _serve(app: object, settings: GatewaySettings) -> tuple[uvicorn.Server, threading.Thread]:
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level="warning",
        access_log=False,
        lifespan="off",
        timeout_graceful_shutdown=1,
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + START_TIMEOUT_S
    while not server.started and thread.is_alive() and time.monotonic() < deadline:
        thread.join(0.02)
    return server, thread


def main(argv: list[str] | None = None) -> int:
    settings = load_settings(GatewaySettings, "gateway", argv, description=__doc__)
    book = HealthBook()
    with Node("gateway", settings) as node:

        def on_liveliness(sample: zenoh.Sample) -> None:
            book.update_liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.monotonic())

        alive_sub = node.session.liveliness().declare_subscriber(ALIVE_KEYS, on_liveliness, history=True)
        statuses = node.subscribe("status", vehicle="*")

        def step(now: float) -> None:
            for key, status in statuses.drain():
                book.update_status(key, status, now)

        server, thread = _serve(build_app(book), settings)
        try:
            if not server.started:
                log.error(
                    "gateway could not serve on %s:%d (port in use or address unavailable)",
                    settings.host,
                    settings.port,
                )
                return 1
            log.info("gateway at http://%s:%d", settings.host, settings.port)
            node.spin(step, period_s=0.2)
        finally:
            server.should_exit = True
            thread.join(3.0)
            alive_sub.undeclare()
    return 0
