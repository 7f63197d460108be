"""`uavugv run collision`: DroNet on every C1 frame it takes (newest only), CollisionRisk out."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from services.collision.core import CollisionCore
from services.collision.infer import DEFAULT_WEIGHTS, make_predictor
from services.collision.settings import CollisionSettings
from services.runtime import Node, load_settings

log = logging.getLogger("collision")


def main(argv: list[str] | None = None) -> int:
    s = load_settings(CollisionSettings, "collision", argv, __doc__)
    weights = Path(s.weights or DEFAULT_WEIGHTS)
    if not weights.is_file():
        log.error("no collision weights at %s (train with `uavugv train collision` or pass --weights)", weights)
        return 2
    predictor = make_predictor(weights, s.backend, s.threads)
    log.info("collision model: %s (%s)", s.weights or DEFAULT_WEIGHTS, type(predictor).__name__)
    core = CollisionCore(predictor, "collision", s.max_age_s)
    with Node("collision", s) as node:
        frames = node.subscribe("frame_c1", max_age_s=s.max_age_s)
        out = node.publisher("collision")
        last_invalid = 0.0

        def step(now: float) -> None:
            nonlocal last_invalid
            for _, frame in frames.drain():
                node.freshness.seen("frame_c1", now)
                t0 = time.perf_counter()
                out.put(core.update(frame, time.time_ns()))
                node.metrics["infer_ms"] = (time.perf_counter() - t0) * 1e3
                if s.max_frames and core.frames + core.rejected >= s.max_frames:
                    node.stop.set()
            now_ns = time.time_ns()
            # Keep publishing while starved, marked invalid, so a consumer sees "stale" rather than silence.
            if core.stale(now_ns) and now - last_invalid >= s.period_s:
                out.put(core.invalid(now_ns))
                last_invalid = now
            node.metrics["frames"] = core.frames
            node.metrics["rejected"] = core.rejected

        node.spin(step, period_s=s.period_s, duration_s=s.duration_s or None)
    return 0
