"""The loop of a service that answers every frame it takes with one message (collision, landing).

The core is handed each frame and the wall clock; while no fresh frame arrives it keeps publishing invalid
outputs every `period_s`, so a consumer sees "stale" rather than silence.
"""

from __future__ import annotations

import time
from typing import Any, Protocol

from schemas.messages import Frame, Struct
from services.runtime.node import Node


class FrameCore(Protocol):
    frames: int
    rejected: int

    def update(self, frame: Frame, now_ns: int) -> Any: ...
    def stale(self, now_ns: int) -> bool: ...
    def invalid(self, now_ns: int) -> Any: ...


class _Settings(Protocol):
    max_age_s: float
    period_s: float
    max_frames: int
    duration_s: float


def run_frame_service(node: Node, core: FrameCore, frame_topic: str, out_topic: str, s: _Settings) -> None:
    frames = node.subscribe(frame_topic, max_age_s=s.max_age_s)
    out = node.publisher(out_topic)
    last_invalid = 0.0

    def step(now: float) -> None:
        nonlocal last_invalid
        for _, frame in frames.drain():
            node.freshness.seen(frame_topic, now)
            t0 = time.perf_counter()
            message: Struct = core.update(frame, time.time_ns())
            out.put(message)
            node.metrics["infer_ms"] = (time.perf_counter() - t0) * 1e3
            if s.max_frames and core.frames + core.rejected >= s.max_frames:
                node.stop.set()
        now_ns = time.time_ns()
        if core.stale(now_ns) and now - last_invalid >= s.period_s:
            out.put(core.invalid(now_ns))
            last_invalid = now
        node.metrics["frames"] = core.frames
        node.metrics["rejected"] = core.rejected

    node.spin(step, period_s=s.period_s, duration_s=s.duration_s or None)
