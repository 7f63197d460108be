"""`uavugv run landing`: looks for the landing pad in every C2 frame it takes (newest only), LandingStatus out."""

from __future__ import annotations

import logging
import time
from pathlib import Path

from services.landing.core import LandingCore
from services.landing.infer import DEFAULT_WEIGHTS, make_estimator
from services.landing.settings import LandingSettings
from services.runtime import Node, load_settings

log = logging.getLogger("landing")


def main(argv: list[str] | None = None) -> int:
    s = load_settings(LandingSettings, "landing", argv, __doc__)
    threshold = s.threshold if s.method == "learned" else None
    weights = Path(s.weights or DEFAULT_WEIGHTS)
    if s.method == "learned" and not weights.is_file():
        log.error(
            "no landing weights at %s (train with `uavugv train landing`, pass --weights, or use --method classical)",
            weights,
        )
        return 2
    estimator = make_estimator(s.method, weights, s.backend, s.threads, threshold)
    log.info("landing detector: %s (%s)", s.method, type(estimator).__name__)
    core = LandingCore(estimator, "landing", s.max_age_s)
    with Node("landing", s) as node:
        frames = node.subscribe("frame_c2", max_age_s=s.max_age_s)
        out = node.publisher("landing")
        last_invalid = 0.0

        def step(now: float) -> None:
            nonlocal last_invalid
            for _, frame in frames.drain():
                node.freshness.seen("frame_c2", now)
                t0 = time.perf_counter()
                out.put(core.update(frame, time.time_ns()))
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
    return 0
