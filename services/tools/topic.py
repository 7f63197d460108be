"""`uavugv topic list|echo|hz`, in the spirit of `ros2 topic`.

echo and hz open Zenoh from the shared flags (default: a client of the router at tcp/127.0.0.1:7447). The
subscriber callback only queues the raw payload; decoding (with the topic's own hardened codec) and printing
happen on the main thread, so a slow terminal never stalls Zenoh. Bytes fields are shown as their length.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import queue
import signal
import statistics
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from typing import Any

import msgspec
import zenoh

from schemas.messages import Struct
from schemas.topics import TOPICS, Topic, topic_for_key
from services.runtime.codec import Codec
from services.runtime.transport import add_zenoh_args, open_session, options_from_args

log = logging.getLogger("topic")
QUEUE_DEPTH = 1024


def _plain(value: Any) -> Any:
    """A decoded message as JSON-ready data, bytes replaced by their length."""
    if isinstance(value, bytes | bytearray | memoryview):
        return f"<{len(value)} bytes>"
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def message_json(message: Struct) -> Any:
    return _plain(msgspec.to_builtins(message, builtin_types=(bytes, bytearray, memoryview)))


class _UsageError(ValueError):
    pass


def _resolve(target: str, vehicle: str) -> str:
    """A registry name (with the vehicle, `*` by default) or a key expression."""
    if target in TOPICS:
        return TOPICS[target].key(vehicle)
    if "/" in target:
        return target
    raise _UsageError(f"unknown topic {target!r}; known: {', '.join(TOPICS)} (or give a key expression)")


class _Decoders:
    """One codec per registry topic, chosen by the concrete key of each sample."""

    def __init__(self) -> None:
        self._codecs: dict[str, Codec[Any]] = {}

    def decode(self, key: str, payload: bytes) -> tuple[Topic | None, Struct | None]:
        t = topic_for_key(key)
        if t is None:
            return None, None
        codec = self._codecs.setdefault(t.name, Codec(t))
        return t, codec.decode(payload, key)

    @property
    def refused(self) -> int:
        return sum(c.invalid + c.oversized for c in self._codecs.values())


@contextmanager
def _subscription(
    args: argparse.Namespace, key: str
) -> Iterator[tuple[queue.Queue[tuple[str, bytes, float]], threading.Event]]:
    samples: queue.Queue[tuple[str, bytes, float]] = queue.Queue(QUEUE_DEPTH)
    stop = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:  # a Zenoh thread: copy and hand over, nothing else
        with suppress(queue.Full):  # a reader that cannot keep up loses the newest, as ros2 topic echo does
            samples.put_nowait((str(sample.key_expr), sample.payload.to_bytes(), time.monotonic()))

    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_session(options_from_args(args)) as session:
            sub = session.declare_subscriber(key, on_sample)
            try:
                yield samples, stop
            finally:
                sub.undeclare()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _emit(line: str) -> bool:
    """Print one line; False once the reader has gone (`| head`)."""
    try:
        print(line, flush=True)
        return True
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return False


def _deadline(duration: float | None) -> float:
    return math.inf if duration is None else time.monotonic() + duration


def cmd_list(args: argparse.Namespace) -> int:
    rows = [
        {
            "name": t.name,
            "key": t.key(args.vehicle, service="<service>" if args.vehicle == "<vehicle>" else None),
            "type": t.type.__name__,
            "tag": t.type.__struct_config__.tag,
            "rate_hz": t.rate_hz,
            "publisher": "<service>" if t.publisher == "{service}" else t.publisher,
            "newest_only": t.newest_only,
            "max_bytes": t.max_bytes,
        }
        for t in TOPICS.values()
    ]
    if args.json:
        _emit(json.dumps(rows, indent=2))
        return 0
    cols = ("name", "key", "type", "rate_hz", "publisher")
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) for c in cols}
    lines = ["  ".join(c.upper().ljust(widths[c]) for c in cols).rstrip()]
    lines += ["  ".join(str(r[c]).ljust(widths[c]) for c in cols).rstrip() for r in rows]
    _emit("\n".join(lines))
    return 0


def cmd_echo(args: argparse.Namespace) -> int:
    key = _resolve(args.topic, args.vehicle)
    decoders = _Decoders()
    printed = 0
    deadline = _deadline(args.duration)
    with _subscription(args, key) as (samples, stop):
        while not stop.is_set() and (args.count is None or printed < args.count) and time.monotonic() < deadline:
            try:
                sample_key, payload, _ = samples.get(timeout=0.05)
            except queue.Empty:
                continue
            t, msg = decoders.decode(sample_key, payload)
            if t is None:
                log.warning("%s: %d bytes on a key outside the registry", sample_key, len(payload))
                continue
            if msg is None:
                continue  # the codec logged why
            body = message_json(msg)
            if args.json:
                line = json.dumps({"key": sample_key, "topic": t.name, "message": body})
            else:
                line = f"# {sample_key} ({t.name})\n{json.dumps(body, indent=2)}\n---"
            if not _emit(line):
                break
            printed += 1
    if args.count is not None and printed < args.count and not stop.is_set():
        print(f"uavugv topic echo: got {printed} of {args.count} messages on {key}", file=sys.stderr)
        return 1
    return 0


def _hz_report(key: str, window: deque[tuple[float, int]], refused: int, span_s: float) -> dict[str, Any]:
    times = [t for t, _ in window]
    dts = [b - a for a, b in zip(times, times[1:], strict=False)]
    elapsed = times[-1] - times[0]
    return {
        "key": key,
        "rate_hz": round((len(times) - 1) / elapsed, 3) if elapsed > 0 else 0.0,
        "min_s": round(min(dts), 6),
        "max_s": round(max(dts), 6),
        "std_s": round(statistics.pstdev(dts), 6),
        "window": len(times),
        "window_s": span_s,
        "bytes_per_s": round(sum(n for _, n in window) / max(elapsed, 1e-9), 1),
        "refused": refused,
    }


def cmd_hz(args: argparse.Namespace) -> int:
    key = _resolve(args.topic, args.vehicle)
    decoders = _Decoders()
    window: deque[tuple[float, int]] = deque()
    reports = 0
    deadline = _deadline(args.duration)
    next_report = time.monotonic() + 1.0
    with _subscription(args, key) as (samples, stop):
        while not stop.is_set() and (args.count is None or reports < args.count):
            now = time.monotonic()
            if now >= deadline:
                break
            if now >= next_report:
                next_report = now + 1.0
                while window and window[0][0] < now - args.window:
                    window.popleft()
                if len(window) < 2:
                    print(f"no new messages on {key}", file=sys.stderr, flush=True)
                    continue
                r = _hz_report(key, window, decoders.refused, args.window)
                text = (
                    json.dumps(r)
                    if args.json
                    else (
                        f"average rate: {r['rate_hz']:.3f} Hz  min {r['min_s']:.4f}s max {r['max_s']:.4f}s "
                        f"std {r['std_s']:.5f}s  window {r['window']}  {r['bytes_per_s'] / 1e6:.3f} MB/s"
                    )
                )
                if not _emit(text):
                    break
                reports += 1
            try:
                sample_key, payload, at = samples.get(timeout=max(0.0, min(next_report, deadline) - now))
            except queue.Empty:
                continue
            _, msg = decoders.decode(sample_key, payload)
            if msg is not None:
                window.append((at, len(payload)))
    return 0


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uavugv topic", description="list, echo and measure the rate of topics")
    sub = p.add_subparsers(dest="cmd", required=True)
    ls = sub.add_parser("list", help="the topic registry")
    ls.add_argument("--json", action="store_true", help="one JSON array instead of a table")
    ls.add_argument("--vehicle", default="<vehicle>", help="fill the vehicle segment of the keys")
    for name, helptext in (("echo", "print messages as they arrive"), ("hz", "measure the rate of a topic")):
        sp = sub.add_parser(name, help=helptext)
        sp.add_argument("topic", metavar="NAME|KEY", help="a registry name (see `topic list`) or a key expression")
        sp.add_argument("--vehicle", default="*", help="vehicle segment for a NAME (default: every vehicle)")
        sp.add_argument("--json", action="store_true", help="one JSON object a line")
        sp.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
        add_zenoh_args(sp)
    echo = sub.choices["echo"]
    echo.add_argument("--count", type=int, default=None, metavar="N", help="exit after N messages")
    hz = sub.choices["hz"]
    hz.add_argument("--window", type=float, default=5.0, metavar="S", help="seconds of samples per report")
    hz.add_argument("--count", type=int, default=None, metavar="N", help="exit after N reports")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level="WARNING", format="%(name)s %(levelname)s %(message)s")
    handler = {"list": cmd_list, "echo": cmd_echo, "hz": cmd_hz}[args.cmd]
    try:
        return handler(args)
    except _UsageError as exc:
        print(f"uavugv topic {args.cmd}: {exc}", file=sys.stderr)
        return 2
    except zenoh.ZError as exc:  # typically: no router where --connect points
        print(
            f"uavugv topic {args.cmd}: cannot open Zenoh: {exc}\n(start a router with `uavugv router` or "
            "`uavugv up`, or pass --connect ENDPOINT / --mode peer)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
