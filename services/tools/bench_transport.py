"""`uavugv bench transport`: latency and throughput of a 640x640 mono8 Frame between two processes.

Two processes, both built on the service runtime (Node, Publisher, Inbox, Codec), so the figures are what a
service sees: the driver publishes a Frame stamped with `time.time_ns()`; the echo process decodes it in its
own loop and answers with a small Detections ack carrying the one-way latency it measured against the stamp.
Both processes read the same system clock (one machine), so that one-way figure needs no clock sync; the
driver also times the round trip (frame there, small ack back). Latency is measured with one frame in flight;
throughput with a window of frames in flight, counting acknowledged frames.

Paths: `router` (both processes are clients of a router: two hops; one is started on a free port unless
--connect names one) and `peer` (direct peer-to-peer TCP on loopback, multicast off).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from schemas import Detections, Frame
from services.runtime import Inbox, Node, NodeSettings, Publisher, encode

MB = 1e6


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _spawn(*args: str, quiet: bool = False) -> subprocess.Popen[bytes]:
    err = subprocess.DEVNULL if quiet else None
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], stdout=subprocess.DEVNULL, stderr=err)


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


@contextmanager
def _router() -> Iterator[str]:
    port = _free_port()
    proc = _spawn("router", "--listen", f"tcp/127.0.0.1:{port}", quiet=True)
    try:
        deadline = time.monotonic() + 20
        while not _port_open(port):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("the bench's router did not start")
            time.sleep(0.02)
        yield f"tcp/127.0.0.1:{port}"
    finally:
        _stop(proc)


def _progress(msg: str) -> None:
    print(f"bench transport: {msg}", file=sys.stderr, flush=True)


# --- the echo side


def run_echo(mode: str, endpoint: str, vehicle: str, max_s: float) -> int:
    settings = NodeSettings(vehicle=vehicle, mode=mode, connect=[endpoint])  # type: ignore[arg-type]
    with Node("bench-echo", settings) as node:
        frames: Inbox[Frame] = node.subscribe("frame_c1", newest_only=False)  # FIFO: throughput counts every one
        acks: Publisher[Detections] = node.publisher("detections")

        def step(now: float) -> None:
            for _, frame in frames.drain():
                latency_ms = max(0.0, (time.time_ns() - frame.header.stamp_ns) / 1e6)
                acks.put(
                    Detections(
                        header=acks.header(),
                        frame_seq=frame.header.seq,
                        width=frame.width,
                        height=frame.height,
                        latency_ms=min(latency_ms, 1e6),
                    )
                )

        node.spin(step, duration_s=max_s)
    return 0


# --- the driver side


class Driver:
    def __init__(self, node: Node, size: int) -> None:
        self.node = node
        self.pub: Publisher[Frame] = node.publisher("frame_c1")
        self.acks: Inbox[Detections] = node.subscribe("detections", newest_only=False)
        self.data = random.Random(0).randbytes(size * size)  # incompressible, seeded
        self.size = size
        self.sent_at: dict[int, float] = {}

    def send(self) -> int:
        h = self.pub.header()
        frame = Frame(header=h, camera="c1", width=self.size, height=self.size, encoding="mono8", data=self.data)
        self.sent_at[h.seq] = time.perf_counter()
        self.pub.put(frame)
        return h.seq

    def acks_within(self, timeout: float) -> list[tuple[Detections, float]]:
        """Acks that arrive within `timeout`, each with the round-trip time of its frame in seconds."""
        deadline = time.perf_counter() + timeout
        while True:
            got = self.acks.drain()
            if got:
                now = time.perf_counter()
                return [(d, now - self.sent_at.pop(d.frame_seq, now)) for _, d in got]
            left = deadline - time.perf_counter()
            if left <= 0:
                return []
            if self.node.wake.wait(left):
                self.node.wake.clear()

    def connect(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.send()
            if self.acks_within(0.25):
                return
        raise RuntimeError("the echo process never answered")

    def latency(self, pings: int) -> tuple[list[float], list[float], int]:
        one_way_ms: list[float] = []
        rtt_ms: list[float] = []
        lost = 0
        for _ in range(pings):
            seq = self.send()
            while True:
                acks = self.acks_within(2.0)
                if not acks:
                    lost += 1
                    break
                mine = [(d, rtt) for d, rtt in acks if d.frame_seq == seq]
                if mine:
                    one_way_ms.append(mine[0][0].latency_ms)
                    rtt_ms.append(mine[0][1] * 1e3)
                    break
        return one_way_ms, rtt_ms, lost

    def throughput(self, duration_s: float, window: int) -> tuple[int, float, int]:
        self.sent_at.clear()
        acked = stalls = 0
        in_flight = 0
        start = time.perf_counter()
        while time.perf_counter() - start < duration_s:
            while in_flight < window:
                self.send()
                in_flight += 1
            acks = self.acks_within(1.0)
            if not acks:  # a frame was lost: start the window again rather than wait forever
                stalls += 1
                in_flight = 0
                continue
            acked += len(acks)
            in_flight = max(0, in_flight - len(acks))
        return acked, time.perf_counter() - start, stalls


def _pct(values: list[float], q: float) -> float:
    return round(float(np.percentile(values, q)), 4) if values else float("nan")


def bench_path(name: str, args: argparse.Namespace, vehicle: str) -> dict[str, Any]:
    with _endpoints(name, args, vehicle) as (driver_settings, echo_mode, echo_endpoint):
        echo = _spawn(
            "bench", "transport", "--role", "echo", "--echo-mode", echo_mode, "--endpoint", echo_endpoint,
            "--vehicle", vehicle,
        )  # fmt: skip
        try:
            with Node("bench-driver", driver_settings, install_signals=False) as node:
                d = Driver(node, args.size)
                payload_bytes = len(encode(Frame(header=d.pub.header(), camera="c1", width=args.size,
                                                 height=args.size, encoding="mono8", data=d.data)))  # fmt: skip
                d.connect(timeout=30)
                d.latency(args.warmup)
                _progress(f"{name}: measuring latency over {args.pings} frames")
                one_way, rtt, lost = d.latency(args.pings)
                _progress(f"{name}: measuring throughput for {args.duration:g} s (window {args.window})")
                acked, elapsed, stalls = d.throughput(args.duration, args.window)
        finally:
            _stop(echo)
    fps = acked / elapsed
    out = {
        f"{name}_one_way_p50_ms": _pct(one_way, 50),
        f"{name}_one_way_p99_ms": _pct(one_way, 99),
        f"{name}_rtt_p50_ms": _pct(rtt, 50),
        f"{name}_rtt_p99_ms": _pct(rtt, 99),
        f"{name}_samples": len(one_way),
        f"{name}_lost": lost,
        f"{name}_frames_per_s": round(fps, 1),
        f"{name}_mb_per_s": round(fps * payload_bytes / MB, 1),
        f"{name}_throughput_stalls": stalls,
        "payload_bytes": payload_bytes,
    }
    _progress(
        f"{name}: one-way p50 {out[f'{name}_one_way_p50_ms']} ms p99 {out[f'{name}_one_way_p99_ms']} ms; "
        f"round trip p50 {out[f'{name}_rtt_p50_ms']} ms; {out[f'{name}_frames_per_s']} frames/s "
        f"{out[f'{name}_mb_per_s']} MB/s; {lost} lost"
    )
    return out


@contextmanager
def _endpoints(name: str, args: argparse.Namespace, vehicle: str) -> Iterator[tuple[NodeSettings, str, str]]:
    """Settings for the driver, and (mode, endpoint) for the echo process, for one path."""
    if name == "peer":
        ep = f"tcp/127.0.0.1:{_free_port()}"
        yield NodeSettings(vehicle=vehicle, mode="peer", listen=[ep], connect=[]), "peer", ep
    elif args.connect:
        yield NodeSettings(vehicle=vehicle, connect=[args.connect]), "client", args.connect
    else:
        with _router() as ep:
            yield NodeSettings(vehicle=vehicle, connect=[ep]), "client", ep


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uavugv bench transport", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    p.add_argument("--paths", default="router,peer", help="comma-separated: router, peer (default: both)")
    p.add_argument("--connect", default=None, metavar="ENDPOINT",
                   help="use this router for the router path instead of starting one")  # fmt: skip
    p.add_argument("--size", type=int, default=640, help="frame side in pixels (mono8)")
    p.add_argument("--pings", type=int, default=500, help="frames timed one at a time")
    p.add_argument("--warmup", type=int, default=50, help="frames sent before timing")
    p.add_argument("--duration", type=float, default=3.0, metavar="S", help="seconds of throughput test")
    p.add_argument("--window", type=int, default=4, help="frames in flight during the throughput test")
    p.add_argument("--role", choices=["driver", "echo"], default="driver", help=argparse.SUPPRESS)
    p.add_argument("--echo-mode", default="client", help=argparse.SUPPRESS)
    p.add_argument("--endpoint", default=None, help=argparse.SUPPRESS)
    p.add_argument("--vehicle", default=None, help=argparse.SUPPRESS)
    p.add_argument("--max-s", type=float, default=300.0, help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.role == "echo":
        return run_echo(args.echo_mode, args.endpoint, args.vehicle, args.max_s)
    paths = [p.strip() for p in args.paths.split(",") if p.strip()]
    if not paths or any(p not in ("router", "peer") for p in paths):
        print("uavugv bench transport: --paths takes router and/or peer", file=sys.stderr)
        return 2
    vehicle = f"bench{os.getpid()}"  # its own key space: never mixes with a system on the same router
    result: dict[str, Any] = {
        "frame": f"{args.size}x{args.size} mono8",
        "one_way": "publish call to decoded in the subscriber's loop, from the sender's time.time_ns() stamp "
        "(both processes on one clock)",
        "rtt": "frame there, small Detections ack back, timed by the sender",
    }
    for name in paths:
        _progress(f"{name}: starting")
        result.update(bench_path(name, args, vehicle))
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:<28} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
