"""A Zenoh router: a Python session opened in router mode, kept open until SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import logging
import signal
import threading

from services.runtime.transport import ZenohOptions, open_session

log = logging.getLogger("router")
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv router", description=__doc__)
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default: {DEFAULT_LISTEN})",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="another router to link to (the drone/ground split), repeatable",
    )
    p.add_argument("--zenoh-config", default=None, metavar="FILE")
    p.add_argument("--lease-ms", type=int, default=None, help="transport lease (link loss noticed after it)")
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    opts = ZenohOptions(
        mode="router",
        connect=tuple(args.connect),
        listen=tuple(args.listen or [DEFAULT_LISTEN]),
        config_file=args.zenoh_config,
        lease_ms=args.lease_ms,
    )
    with open_session(opts) as session:
        log.info(
            "router %s listening on %s, linked to %s",
            session.info.zid(),
            list(opts.listen),
            list(opts.connect) or "nothing",
        )
        stop.wait()
    log.info("router stopped")
    return 0
