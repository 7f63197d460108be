"""`uavugv run collision`: DroNet on every C1 frame it takes (newest only), CollisionRisk out."""

from __future__ import annotations

import logging
from pathlib import Path

from services.collision.core import CollisionCore
from services.collision.infer import DEFAULT_WEIGHTS, make_predictor
from services.collision.settings import CollisionSettings
from services.runtime import Node, load_settings
from services.runtime.frameloop import run_frame_service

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
        run_frame_service(node, core, "frame_c1", "collision", s)
    return 0
