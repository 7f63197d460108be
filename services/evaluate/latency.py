"""`uavugv bench latency`: frame-to-command latency and sustained FPS through real Zenoh processes.

A router and the detector, heading, collision, landing and controller services start as processes, exactly as
`uavugv up` starts them. This bench plays the camera: it publishes C1 (and C2) frames rendered once from the
simulated lab, and listens for cmd_vel. Every command carries the sequence of the frame it came from, so
frame-to-command time is the receipt time of the first command for frame k minus the moment frame k was put.
`detector_ms` is the detector's own per-frame time (Detections.latency_ms). The share of valid messages per topic
is reported too: a service without its shipped weights publishes valid=False, and its latency then means little.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from schemas.messages import Frame, Header
from schemas.topics import topic
from services.runtime.codec import Codec, encode
from services.runtime.transport import ZenohOptions, open_session

ROOT = Path(__file__).resolve().parents[2]
SERVICES = ("detector", "heading", "collision", "landing", "controller")
WATCH = ("detections", "heading", "collision", "landing", "cmd_vel")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def render_frames(n: int, size: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """n consecutive C1 frames (and C2 frames) of one sim scene with UGVs in view; falls back to noise."""
    try:
        from services.sim.config import CameraConfig, WorldConfig
        from services.sim.world import World

        cfg = WorldConfig(seed=seed, c1=CameraConfig(width=size, height=size), ugv_count=(1, 3))
        c1, c2 = [], []
        with World(cfg) as w:
            for _ in range(n):
                c1.append(w.render("c1", boxes=False)[0])
                c2.append(w.render("c2", boxes=False)[0])
                w.step(1.0 / 15.0)
        return c1, c2
    except Exception as exc:  # no sim yet: the latency through the pipeline is still measurable
        print(f"bench latency: sim frames unavailable ({exc}); using noise frames", file=sys.stderr)
        rng = np.random.default_rng(seed)
        return (
            [rng.integers(0, 255, (size, size), dtype=np.uint8) for _ in range(n)],
            [rng.integers(0, 255, (320, 320), dtype=np.uint8) for _ in range(n)],
        )


class Listener:
    """Zenoh callbacks only record (receipt time, payload); decoding happens after the run."""

    def __init__(self, session: Any, vehicle: str) -> None:
        self.got: dict[str, deque[tuple[float, bytes]]] = {n: deque() for n in (*WATCH, "status")}
        self._subs = [session.declare_subscriber(topic(n).key(vehicle), self._cb(n)) for n in WATCH]
        self._subs.append(session.declare_subscriber(f"uavugv/{vehicle}/*/status", self._cb("status")))

    def _cb(self, name: str) -> Any:
        box = self.got[name]
        return lambda sample: box.append((time.perf_counter(), sample.payload.to_bytes()))

    def decoded(self, name: str) -> list[tuple[float, Any]]:
        codec: Codec[Any] = Codec(topic(name))
        return [(t, m) for t, raw in list(self.got[name]) if (m := codec.decode(raw)) is not None]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


def start(args: argparse.Namespace, endpoint: str, logs: Path) -> list[subprocess.Popen[bytes]]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs = []
    cmd = [sys.executable, "-m", "services.cli"]
    logs.mkdir(parents=True, exist_ok=True)
    procs.append(
        subprocess.Popen(
            [*cmd, "router", "--listen", endpoint],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=open(logs / "router.log", "wb"),  # noqa: SIM115
        )
    )
    port = int(endpoint.rsplit(":", 1)[1])
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and not _port_open(port):
        time.sleep(0.05)
    for name in args.services:
        extra = ["--log-level", "warning"] + (["--threads", str(args.threads)] if name == "detector" else [])
        procs.append(
            subprocess.Popen(
                [*cmd, "run", name, "--connect", endpoint, *extra],
                cwd=ROOT,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=open(logs / f"{name}.log", "wb"),  # noqa: SIM115
            )
        )
    return procs


def stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in reversed(procs):
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _wait_up(lst: Listener, procs: dict[str, subprocess.Popen[bytes]], timeout_s: float) -> tuple[list[str], list[str]]:
    """Wait for a status from every service still running; (missing, exited)."""
    deadline = time.monotonic() + timeout_s
    codec: Codec[Any] = Codec(topic("status"))
    while True:
        seen = {m.service for _, raw in list(lst.got["status"]) if (m := codec.decode(raw)) is not None}
        exited = [n for n, p in procs.items() if p.poll() is not None]
        missing = [n for n in procs if n not in seen and n not in exited]
        if not missing or time.monotonic() >= deadline:
            return missing, exited
        time.sleep(0.1)


def play(
    session: Any, args: argparse.Namespace, c1: list[np.ndarray], c2: list[np.ndarray], n: int, first_seq: int
) -> dict[int, float]:
    """Put n frame pairs at `rate_hz`; returns seq -> perf_counter() at put."""
    p1 = session.declare_publisher(topic("frame_c1").key(args.vehicle))
    p2 = session.declare_publisher(topic("frame_c2").key(args.vehicle))
    sent: dict[int, float] = {}
    period = 1.0 / args.rate_hz
    t_next = time.perf_counter()
    for i in range(n):
        seq = first_seq + i
        a, b = c1[i % len(c1)], c2[i % len(c2)]
        f1 = Frame(
            header=Header(stamp_ns=time.time_ns(), seq=seq, source="bench"),
            camera="c1",
            width=a.shape[1],
            height=a.shape[0],
            encoding="mono8",
            data=a.tobytes(),
        )
        f2 = Frame(
            header=Header(stamp_ns=time.time_ns(), seq=seq, source="bench"),
            camera="c2",
            width=b.shape[1],
            height=b.shape[0],
            encoding="mono8",
            data=b.tobytes(),
        )
        payload1, payload2 = encode(f1), encode(f2)
        sent[seq] = time.perf_counter()
        p1.put(payload1)
        p2.put(payload2)
        t_next += period
        time.sleep(max(0.0, t_next - time.perf_counter()))
    p1.undeclare()
    p2.undeclare()
    return sent


def measure(lst: Listener, sent: dict[int, float], t_start: float, t_end: float) -> dict[str, Any]:
    first_cmd: dict[int, float] = {}
    for t, m in lst.decoded("cmd_vel"):
        if m.frame_seq in sent and m.frame_seq not in first_cmd:
            first_cmd[m.frame_seq] = t
    lat = np.array([first_cmd[k] - sent[k] for k in first_cmd]) * 1000.0
    det = [(t, m) for t, m in lst.decoded("detections") if t >= t_start]
    first_det: dict[int, float] = {}
    for t, m in det:
        if m.frame_seq in sent and m.frame_seq not in first_det:
            first_det[m.frame_seq] = t
    det_lat = np.array([first_det[k] - sent[k] for k in first_det]) * 1000.0
    det_ms = np.array([m.latency_ms for _, m in det if m.header.valid and m.frame_seq in sent])
    valid = {}
    for name in WATCH:
        msgs = [m for t, m in lst.decoded(name) if t_start <= t <= t_end + 1.0]
        valid[name] = round(sum(m.header.valid for m in msgs) / len(msgs), 3) if msgs else None

    def pct(a: np.ndarray, q: float) -> float | None:
        return round(float(np.percentile(a, q)), 2) if a.size else None

    window = max(1e-9, t_end - t_start)
    return {
        "frame_to_command_ms_p50": pct(lat, 50),
        "frame_to_command_ms_p99": pct(lat, 99),
        "frame_to_detections_ms_p50": pct(det_lat, 50),  # frame put → its Detections back (valid or not)
        "frame_to_detections_ms_p99": pct(det_lat, 99),
        "detector_ms_p50": pct(det_ms, 50),
        "detector_ms_p99": pct(det_ms, 99),
        "offered_fps": round(len(sent) / window, 2),
        "sustained_fps": round(len(first_cmd) / window, 2),  # distinct frames that produced a command
        "frames_sent": len(sent),
        "frames_commanded": len(first_cmd),
        "detections_fps": round(len({m.frame_seq for _, m in det}) / window, 2),
        "valid_share": valid,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="uavugv bench latency", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--frames", type=int, default=300, help="measured frames")
    p.add_argument("--warmup", type=int, default=60, help="frames sent before measuring (model warm-up)")
    p.add_argument("--rate-hz", type=float, default=30.0, help="offered camera rate")
    p.add_argument("--size", type=int, default=640, help="C1 frame size (square), the shipped input size")
    p.add_argument("--threads", type=int, default=2, help="detector threads")
    p.add_argument("--services", type=lambda s: s.split(","), default=list(SERVICES))
    p.add_argument("--vehicle", default="uav1")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--startup-s", type=float, default=120.0, help="wait this long for every service's status")
    p.add_argument("--logs", type=Path, default=ROOT / "runs" / "bench_latency")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    c1, c2 = render_frames(20, args.size, args.seed)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    procs = start(args, endpoint, args.logs)
    rc = 0
    try:
        with open_session(ZenohOptions(connect=(endpoint,))) as session:
            lst = Listener(session, args.vehicle)
            missing, exited = _wait_up(lst, dict(zip(args.services, procs[1:], strict=True)), args.startup_s)
            if exited:
                print(
                    f"bench latency: {exited} exited at start (see {args.logs}/NAME.log); measuring without them",
                    file=sys.stderr,
                )
            if missing or "controller" in exited:
                print(f"bench latency: no status from {missing or ['controller']} (logs: {args.logs})", file=sys.stderr)
                rc = 1
            else:
                play(session, args, c1, c2, args.warmup, 1)
                t0 = time.perf_counter()
                sent = play(session, args, c1, c2, args.frames, 1 + args.warmup)
                t1 = time.perf_counter()
                deadline = time.monotonic() + 2.0  # let the last commands arrive
                while time.monotonic() < deadline:
                    time.sleep(0.05)
                out = measure(lst, sent, t0, t1)
                out.update(
                    exited=exited,
                    size=args.size,
                    rate_hz=args.rate_hz,
                    services=args.services,
                    cpus=os.cpu_count(),
                    load_avg_1m=round(os.getloadavg()[0], 2),
                    transport="zenoh (router + processes)",
                )
                print(json.dumps(out) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))
            lst.close()
    finally:
        stop(procs)
        threading.Event().wait(0)  # nothing to join: every child was waited on
    return rc
