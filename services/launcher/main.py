"""`uavugv up`: a Zenoh router and a profile's services as separate processes, supervised until stopped.

The router starts first and the services only once it accepts connections (a Zenoh client that finds no router
fails to open). Every service connects to this router explicitly; the split deployment links routers instead:
the ground side listens where the drone can reach it (`--listen tcp/0.0.0.0:7447`), the drone's router connects
to it (`--connect tcp/<ground>:7447`).
"""

from __future__ import annotations

import argparse
import logging
import shlex
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType

from services.launcher.profiles import (
    DEFAULT_SOURCE,
    PROFILES_FILE,
    ROOT,
    SOURCES,
    ProfileError,
    load_profiles,
    service_exists,
)
from services.launcher.supervisor import Supervisor

log = logging.getLogger("launcher")
DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
ROUTER_START_TIMEOUT_S = 15.0


@dataclass
class UpOptions:
    profile: str = "all"
    source: str = DEFAULT_SOURCE
    vehicle: str = "uav1"
    listen: list[str] = field(default_factory=lambda: [DEFAULT_LISTEN])
    connect: list[str] = field(default_factory=list)
    gateway_port: int = 8080
    service_args: dict[str, list[str]] = field(default_factory=dict)
    clock_args: dict[str, list[str]] = field(default_factory=dict)  # clock_args(): before service_args, which win
    profiles_file: Path = PROFILES_FILE
    service_log_level: str | None = None  # passed to every service as --log-level (the demo keeps them quiet)


LOCKSTEP_WAIT_S = 5.0  # how long the lab waits for a command before it steps anyway (a slow laptop's frame: ~0.5 s)


def clock_args(clock: str, fps: float) -> dict[str, list[str]]:
    """Each service's arguments for the sim's clock. In lockstep the controller counts time in frames (frame_seq /
    fps, the time the world moves by), as every service stamps its messages with the wall clock, and the wall-clock
    staleness limits of the services that see frames become the time the lab waits for an answer: between two
    frames of a slow stack they would otherwise call their input stale (and say so) while the lab is only waiting."""
    sim = ["--clock", clock, "--fps", f"{fps:g}"]
    if clock == "realtime":
        return {"sim": sim}
    wait = f"{LOCKSTEP_WAIT_S:g}"
    return {
        "sim": [*sim, "--lockstep-max-speed", "1", "--lockstep-timeout-s", wait],
        "controller": ["--clock", "frames", "--frame-period-s", f"{1.0 / fps:.9g}"],
        "heading": ["--stale-age-s", wait],
        "collision": ["--max-age-s", wait],
        "landing": ["--max-age-s", wait],
    }


def _fps(text: str) -> float:
    fps = float(text)
    if not 0.0 < fps <= 240.0:  # the sim's own bound
        raise argparse.ArgumentTypeError(f"{text}: frames per second in (0, 240]")
    return fps


def add_clock_args(p: argparse.ArgumentParser, default: str) -> None:
    p.add_argument(
        "--clock",
        choices=("lockstep", "realtime"),
        default=default,
        help=f"the sim source's clock (default {default}): lockstep, the lab waits for each command and runs at most "
        "real time, so a slow machine flies in slow motion; realtime, the lab runs on the wall clock as a flight would",
    )
    p.add_argument("--fps", type=_fps, default=15.0, help="the sim source's frames per second of sim time")


def add_up_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="all", help="profile from the profiles file (all, drone, ground)")
    p.add_argument("--source", choices=SOURCES, default=DEFAULT_SOURCE, help="frame source service")
    p.add_argument("--vehicle", default="uav1", help="vehicle id passed to every service")
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="EP",
        help=f"router listen endpoint, repeatable (default {DEFAULT_LISTEN})",
    )
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="EP",
        help="another router for this router to link to (drone -> ground), repeatable",
    )
    p.add_argument("--gateway-port", type=int, default=8080, help="gateway HTTP port")
    p.add_argument(
        "--service-args",
        action="append",
        default=[],
        metavar="NAME=ARGS",
        help="extra arguments for one service, e.g. camera='--source clip.avi --loop', repeatable",
    )
    p.add_argument("--profiles", type=Path, default=PROFILES_FILE, help="profiles file")
    add_clock_args(p, default="realtime")


def options_from(args: argparse.Namespace) -> UpOptions:
    extra: dict[str, list[str]] = {}
    for item in args.service_args:
        name, sep, rest = item.partition("=")
        if not sep or not name:
            raise SystemExit(f"uavugv up: --service-args wants NAME=ARGS, got {item!r}")
        extra.setdefault(name, []).extend(shlex.split(rest))
    return UpOptions(
        profile=args.profile,
        source=args.source,
        vehicle=args.vehicle,
        listen=args.listen or [DEFAULT_LISTEN],
        connect=args.connect,
        gateway_port=args.gateway_port,
        service_args=extra,
        clock_args=clock_args(args.clock, args.fps) if args.source == "sim" else {},
        profiles_file=args.profiles,
    )


def local_endpoint(listen: str) -> str:
    """Where a process on this machine reaches a router listening on `listen` (0.0.0.0 becomes loopback)."""
    proto, _, addr = listen.partition("/")
    host, _, port = addr.rpartition(":")
    if host in ("0.0.0.0", "[::]", "", "*"):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def _tcp_open(endpoint: str) -> bool:
    proto, _, addr = endpoint.partition("/")
    host, _, port = addr.rpartition(":")
    if proto != "tcp" or not port.isdigit():
        return True  # not a TCP endpoint we can probe; trust the router
    with socket.socket(socket.AF_INET6 if host.startswith("[") else socket.AF_INET) as s:
        s.settimeout(0.2)
        return s.connect_ex((host.strip("[]"), int(port))) == 0


class Launcher:
    """Plans, starts and supervises one profile. `uavugv demo` drives it the same way `up` does."""

    def __init__(self, opts: UpOptions) -> None:
        self.opts = opts
        self.sup = Supervisor(cwd=ROOT)
        self.router_endpoint = local_endpoint(opts.listen[0])
        self.gateway_url: str | None = None
        self.skipped: list[str] = []
        self._plan()

    def _plan(self) -> None:
        o = self.opts
        profiles = load_profiles(o.profiles_file)
        py = [sys.executable, "-m", "services.cli"]
        router = [*py, "router"] + [a for ep in o.listen for a in ("--listen", ep)]
        router += [a for ep in o.connect for a in ("--connect", ep)]
        self.router = self.sup.add("router", router, group=0)
        for entry in profiles.members(o.profile, o.source):
            if not service_exists(entry.name):
                self.skipped.append(entry.name)
                log.warning("skipping %s: services/%s/main.py does not exist yet", entry.name, entry.name)
                continue
            argv = [*py, "run", entry.name, *entry.args, "--vehicle", o.vehicle, "--connect", self.router_endpoint]
            if entry.name == "gateway":
                argv += ["--port", str(o.gateway_port)]
                self.gateway_url = f"http://127.0.0.1:{o.gateway_port}"
            if o.service_log_level:
                argv += ["--log-level", o.service_log_level]
            argv += o.clock_args.get(entry.name, []) + o.service_args.get(entry.name, [])  # the last one wins
            self.sup.add(entry.name, argv)
        unknown = set(o.service_args) - {c.name for c in self.sup.children}
        if unknown:
            log.warning("--service-args for services not in this run: %s", ", ".join(sorted(unknown)))

    def start(self, stop: threading.Event) -> bool:
        """Start the router, wait for it, then every service. False when stopped or the router never came up."""
        busy = [ep for ep in [self.router_endpoint] if _tcp_open(ep)]
        if self.gateway_url:
            busy += [self.gateway_url] if _tcp_open(f"tcp/127.0.0.1:{self.opts.gateway_port}") else []
        if busy:
            # Another router there would silently take our services; a taken gateway port would crash-loop.
            log.error("already in use: %s (another `uavugv up`?); choose --listen / --gateway-port", ", ".join(busy))
            return False
        self.sup.start(self.router)
        deadline = time.monotonic() + ROUTER_START_TIMEOUT_S
        while not _tcp_open(self.router_endpoint):
            if stop.wait(0.05):
                return False
            if self.router.proc is not None and self.router.proc.poll() is not None:
                log.error(
                    "router exited with %s before listening on %s", self.router.proc.returncode, self.router_endpoint
                )
                return False
            if time.monotonic() > deadline:
                log.error("router not listening on %s after %.0f s", self.router_endpoint, ROUTER_START_TIMEOUT_S)
                return False
        log.info("router up at %s", self.router_endpoint)
        for child in self.sup.children:
            if child is not self.router:
                self.sup.start(child)
        return True

    def poll(self) -> None:
        self.sup.poll()

    def stop(self) -> None:
        log.info("stopping %d processes", len(self.sup.running()))
        self.sup.stop()
        log.info("all stopped")


def install_stop_signals(stop: threading.Event) -> None:
    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="uavugv up", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_up_args(p)
    p.add_argument("--compose", action="store_true", help="print the docker-compose file for the profiles and exit")
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.compose:
        from services.launcher.compose import render

        sys.stdout.write(render(load_profiles(args.profiles)))
        return 0
    try:
        launcher = Launcher(options_from(args))
    except ProfileError as exc:
        p.error(str(exc))
    stop = threading.Event()
    install_stop_signals(stop)
    if launcher.gateway_url:
        print(f"gateway: {launcher.gateway_url}  (GET /health, /topics)", flush=True)
    else:
        print(f"gateway: not in profile {args.profile!r} (it runs with the ground profile)", flush=True)
    rc = 0
    try:
        if launcher.start(stop):
            while not stop.wait(0.1):
                launcher.poll()
        elif not stop.is_set():
            rc = 1
    finally:
        launcher.stop()
    return rc
