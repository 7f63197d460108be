"""`uavugv demo`: the whole system that exists, live, with a one-line status and a summary at the end.

The frame source is the simulated lab (`--source sim`, the default): the controller flies its UAV. By default
the lab runs in lockstep with the stack (`--clock lockstep`): the world advances one frame when the command for
the last one is in, and never faster than real time, so the flight is the one the controller was tuned for on any
machine — realtime on a fast one, slowed down (the status line says how much) on a slow laptop. `--clock
realtime` runs the lab on the wall clock, as a real flight would: a stack slower than the frame rate then flies
on late, sparse commands. With
`--source camera` it is the camera service reading a short synthetic clip the demo writes itself (or the video or
image folder given with `--video`). The status line leads with the flight: controller state, heading error, FPS.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from services.launcher.main import DEFAULT_LISTEN, Launcher, UpOptions, add_clock_args, clock_args, install_stop_signals
from services.launcher.profiles import PROFILES_FILE, ROOT, SOURCES

log = logging.getLogger("demo")
DEFAULT_SOURCE = "sim"
CLIP = ROOT / "runs" / "demo" / "synthetic.avi"


def synthetic_clip(path: Path, frames: int = 150, width: int = 320, height: int = 240, fps: float = 30.0) -> Path:
    """A few seconds of a dark box (a stand-in UGV) crossing a textured floor; written once, then reused."""
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    floor = cv2.GaussianBlur(rng.integers(90, 170, (height, width), dtype=np.uint8), (7, 7), 0)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height), True)
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {path}")
    for i in range(frames):
        img = cv2.cvtColor(floor, cv2.COLOR_GRAY2BGR)
        x = int((width - 60) * (0.5 + 0.45 * np.sin(2 * np.pi * i / frames)))
        y = int(height * 0.55 + 10 * np.cos(4 * np.pi * i / frames))
        cv2.rectangle(img, (x, y), (x + 60, y + 36), (30, 30, 30), -1)
        cv2.putText(img, f"{i:03d}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
        writer.write(img)
    writer.release()
    return path


def fetch_health(url: str) -> dict[str, Any] | None:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=0.5) as resp:
            data: dict[str, Any] = json.loads(resp.read())
            return data
    except (urllib.error.URLError, OSError, ValueError):
        return None


def flight_status(services: dict[str, Any]) -> str:
    """The controller's state, its heading error and the frame source's FPS, e.g. `approach err=+0.42° 14.9fps`."""
    ctl = next((v for k, v in services.items() if k.endswith("/controller") and v.get("status")), None)
    src = next((v for k, v in services.items() if k.split("/")[-1] in SOURCES and v.get("status")), None)
    if ctl is None:
        return ""
    status = ctl["status"]
    state, _, reason = (status.get("detail") or "?").partition(": ")
    if len(reason) > 60:  # one status line; the whole reason is in the controller's status on the gateway
        reason = reason[:57] + "..."
    out = [f"{state} ({reason})" if state == "hover" and reason else state]
    err = status.get("metrics", {}).get("heading_error_deg")
    if err is not None:
        out.append(f"err={err:+.2f}°")
    metrics = src["status"].get("metrics", {}) if src is not None else {}
    if "fps" in metrics:
        out.append(f"{metrics['fps']:.1f}fps")
    if "speed" in metrics:  # the sim: sim seconds per wall second (below 1: a lockstep lab slowed to the stack)
        out.append(f"sim x{metrics['speed']:.2f}")
    return " ".join(out)


def status_line(elapsed_s: float, health: dict[str, Any] | None, expected: tuple[str, ...] = ()) -> str:
    """One line: how many services are alive (of those seen and those launched), each one's state and FPS."""
    if health is None:
        return f"[{elapsed_s:5.0f}s] waiting for the gateway"
    services: dict[str, Any] = health["services"]
    seen = {name.split("/", 1)[1] for name in services}
    pending = [n for n in expected if n not in seen]
    parts = [f"[{elapsed_s:5.0f}s] {health['alive']}/{len(services) + len(pending)} alive"]
    flight = flight_status(services)
    if flight:
        parts.append(flight)
    for name, svc in services.items():
        state = (svc["state"] or "?") if svc["alive"] else "down"
        metrics = (svc["status"] or {}).get("metrics", {})
        fps = f" {metrics['fps']:.1f}fps" if "fps" in metrics else ""
        parts.append(f"{name.split('/', 1)[1]}:{state}{fps}")
    parts += [f"{n}:starting" for n in pending]
    return " | ".join(parts)


def summary(launcher: Launcher, health: dict[str, Any] | None, elapsed_s: float) -> list[str]:
    lines = [f"demo ran {elapsed_s:.1f} s"]
    services = (health or {}).get("services", {})
    for child in launcher.sup.children:
        svc = services.get(f"{launcher.opts.vehicle}/{child.name}", {})
        status = svc.get("status") or {}
        sent = {k: v for k, v in status.get("counters", {}).items() if k.endswith("_sent")}
        fps = status.get("metrics", {}).get("fps")
        extra = "".join(f" {k}={v}" for k, v in sent.items()) + (f" fps={fps:.1f}" if fps is not None else "")
        end = child.final or ("stopped" if child.pids else "not started")
        lines.append(f"  {child.name:<11} restarts={child.restarts} end={end}{extra}")
    if launcher.skipped:
        lines.append(f"  not built yet: {', '.join(launcher.skipped)}")
    flight = flight_status(services)
    if flight:
        lines.append(f"  flight at the end: {flight}")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="uavugv demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--source",
        choices=SOURCES,
        default=None,
        help=f"frame source service (default: {DEFAULT_SOURCE}; camera when --video is given)",
    )
    p.add_argument(
        "--video",
        default=None,
        help="video file, image folder or device for the camera (default: a synthetic clip written to runs/demo/)",
    )
    add_clock_args(p, default="lockstep")
    p.add_argument("--duration", type=float, default=0.0, help="seconds to run (default: until Ctrl-C)")
    p.add_argument("--rate-hz", type=float, default=30.0, help="camera frame rate")
    p.add_argument("--gateway-port", type=int, default=8080)
    p.add_argument("--listen", default=DEFAULT_LISTEN, help="router endpoint")
    p.add_argument("--vehicle", default="uav1")
    p.add_argument("--profiles", type=Path, default=PROFILES_FILE, help="profiles file (its `all` profile runs)")
    args = p.parse_args(argv)
    args.source = args.source or ("camera" if args.video else DEFAULT_SOURCE)
    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    logging.getLogger("launcher").setLevel("INFO")

    extra: dict[str, list[str]] = {}
    if args.source == "camera":
        video = args.video or str(synthetic_clip(CLIP))
        extra["camera"] = ["--source", video, "--loop", "--rate-hz", str(args.rate_hz)]
    opts = UpOptions(
        profile="all",
        source=args.source,
        vehicle=args.vehicle,
        listen=[args.listen],
        gateway_port=args.gateway_port,
        service_args=extra,
        clock_args=clock_args(args.clock, args.fps) if args.source == "sim" else {},
        service_log_level="warning",
        profiles_file=args.profiles,
    )
    launcher = Launcher(opts)
    stop = threading.Event()
    install_stop_signals(stop)
    url = launcher.gateway_url or f"http://127.0.0.1:{args.gateway_port}"
    print(f"gateway: {url}  (GET /health, /topics)   Ctrl-C to stop", flush=True)
    started = time.monotonic()
    rc, health, timeline = 0, None, Timeline()
    try:
        if launcher.start(stop):
            realtime_fps = args.fps if args.source == "sim" and args.clock == "realtime" else None
            health = _watch(launcher, stop, url, started, args.duration, realtime_fps, timeline)
        elif not stop.is_set():
            rc = 1
    finally:
        elapsed = time.monotonic() - started
        health = fetch_health(url) or health
        timeline.observe(health, elapsed)
        launcher.stop()
        lines = summary(launcher, health, elapsed)
        if timeline.states:
            lines.append(f"  flight: {timeline.text()}")
        print("\n".join(lines), flush=True)
    return rc


class Timeline:
    """The controller's states as the demo saw them (it polls /health once a second): when each began, in wall
    seconds since the start and, with the sim source, in sim seconds, which is what a lockstep flight runs on."""

    def __init__(self) -> None:
        self.states: list[tuple[str, float, float | None]] = []

    def observe(self, health: dict[str, Any] | None, wall_s: float) -> None:
        services = (health or {}).get("services") or {}
        ctl = next((v for k, v in services.items() if k.endswith("/controller") and v.get("status")), None)
        if ctl is None:
            return
        state = (ctl["status"].get("detail") or "").partition(": ")[0]
        if not state:  # up, no command sent yet
            return
        sim = next((v for k, v in services.items() if k.endswith("/sim") and v.get("status")), None)
        sim_s = (sim["status"].get("metrics") or {}).get("sim_time_s") if sim is not None else None
        if not self.states or self.states[-1][0] != state:
            self.states.append((state, wall_s, sim_s))

    def text(self) -> str:
        """e.g. `hover 5s -> align 11s (sim 0.4s) -> approach 41s (sim 6.1s) -> land 76s (sim 13.0s)`."""
        parts = [f"{st} {w:.0f}s" + (f" (sim {t:.1f}s)" if t is not None else "") for st, w, t in self.states]
        return " -> ".join(parts)


def slow_stack_warning(health: dict[str, Any] | None, fps: float) -> str | None:
    """The realtime lab's warning when the stack answers under half the frame rate: the controller then flies on
    late, sparse commands (3.6 of 15 frames/s on a 2-core machine: abort, land, stale hover, search in 70 s)."""
    sim = next((v for k, v in ((health or {}).get("services") or {}).items() if k.endswith("/sim")), None)
    got = (((sim or {}).get("status") or {}).get("metrics") or {}).get("fps")
    if got is None or got >= fps / 2:
        return None
    return (
        f"warning: the stack runs {got:.1f} of {fps:g} frames/s on this machine, so the flight is not the one the "
        "controller was tuned for; `uavugv demo` (lockstep, the default) slows the lab down to the stack instead"
    )


def _watch(
    launcher: Launcher,
    stop: threading.Event,
    url: str,
    started: float,
    duration_s: float,
    realtime_fps: float | None = None,
    timeline: Timeline | None = None,
) -> dict[str, Any] | None:
    """Supervise until stopped or `duration_s` (0: no limit), printing the status line; the last /health.
    `realtime_fps`: the realtime lab's frame rate, to warn once when the stack cannot keep up with it;
    `timeline`: fed every poll (once a second), whatever the status line's pace."""
    tty = sys.stdout.isatty()
    health: dict[str, Any] | None = None
    warned = realtime_fps is None
    next_poll = next_line = time.monotonic()
    while not stop.wait(0.1):
        launcher.poll()
        now = time.monotonic()
        if duration_s and now - started >= duration_s:
            break
        if now >= next_poll:
            health = fetch_health(url) or health
            if timeline is not None:
                timeline.observe(health, now - started)
            next_poll = now + 1.0
        if now >= next_line:
            expected = tuple(c.name for c in launcher.sup.children if c.name != "router")
            line = status_line(now - started, health, expected)
            if not warned and realtime_fps is not None and now - started > 20.0:  # past the start-up
                warning = slow_stack_warning(health, realtime_fps)
                if warning:
                    print(("\n" if tty else "") + warning, flush=True)
                    warned = True
            # On a terminal the line rewrites itself; in a log, one line every few seconds.
            print(f"\r{line:<110}" if tty else line, end="" if tty else "\n", flush=True)
            next_line = now + (1.0 if tty else 5.0)
    if tty:
        print()
    return health
