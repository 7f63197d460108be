"""The Zenoh flags every service and tool shares, and the session they open.

Default: a client of the router at tcp/127.0.0.1:7447 with multicast scouting off, which is what works both on
one machine and inside containers (Docker networks carry no multicast).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from typing import Literal

import zenoh

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
Mode = Literal["client", "peer", "router"]


@dataclass(frozen=True)
class ZenohOptions:
    mode: Mode = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ()
    config_file: str | None = None
    multicast: bool = False
    lease_ms: int | None = None
    extra: dict[str, object] = field(default_factory=dict)


def add_zenoh_args(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--mode", choices=["client", "peer", "router"], default=None, help="zenoh session mode (default: client)"
    )
    g.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"endpoint to connect to, repeatable (default: {DEFAULT_ROUTER})",
    )
    g.add_argument(
        "--listen", action="append", default=None, metavar="ENDPOINT", help="endpoint to listen on, repeatable"
    )
    g.add_argument("--zenoh-config", default=None, metavar="FILE", help="a zenoh JSON5 config file")
    g.add_argument(
        "--multicast", action=argparse.BooleanOptionalAction, default=None, help="multicast scouting (default: off)"
    )


def options_from_args(args: argparse.Namespace) -> ZenohOptions:
    base = ZenohOptions()
    return ZenohOptions(
        mode=args.mode or base.mode,
        connect=tuple(args.connect) if args.connect is not None else base.connect,
        listen=tuple(args.listen or ()),
        config_file=args.zenoh_config,
        multicast=bool(args.multicast) if args.multicast is not None else base.multicast,
    )


def make_config(opts: ZenohOptions) -> zenoh.Config:
    conf = zenoh.Config.from_file(opts.config_file) if opts.config_file else zenoh.Config()
    conf.insert_json5("mode", json.dumps(opts.mode))
    # A router connects to nothing unless told: its default is to wait for clients.
    connect = [e for e in opts.connect if not (opts.mode == "router" and e == DEFAULT_ROUTER)]
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    if opts.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(opts.multicast))
    if opts.lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", json.dumps(opts.lease_ms))
    for path, value in opts.extra.items():
        conf.insert_json5(path, json.dumps(value))
    return conf


def open_session(opts: ZenohOptions) -> zenoh.Session:
    return zenoh.open(make_config(opts))
