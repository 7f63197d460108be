"""`uavugv run landing`: looks for the landing pad in every C2 frame it takes (newest only), LandingStatus out."""

from __future__ import annotations

import logging
from pathlib import Path

from services.landing.core import LandingCore
from services.landing.infer import DEFAULT_WEIGHTS, make_estimator
from services.landing.settings import LandingSettings
from services.runtime import Node, load_settings
from services.runtime.frameloop import run_frame_service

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
        run_frame_service(node, core, "frame_c2", "landing", s)
    return 0
