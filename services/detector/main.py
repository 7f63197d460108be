"""`uavugv run detector`: C1 frames in, Detections out (see core.py for the rules, README.md for the contract)."""

from __future__ import annotations

import logging
import sys
from typing import TYPE_CHECKING, Any

from schemas.topics import parse_key
from services.detector.core import DetectorCore, Model
from services.detector.settings import DetectorSettings
from services.runtime import Node, Publisher, load_settings

if TYPE_CHECKING:
    from services.detector.refine import RefineConfig
    from services.detector.split import SplitConfig

log = logging.getLogger("detector")


def refine_config(s: DetectorSettings) -> RefineConfig | None:
    """The second pass as the settings ask for it: a RefineConfig, or None when `refine` is off."""
    from services.detector.refine import RefineConfig

    return RefineConfig(conf=s.refine_conf) if s.refine else None


def split_config(s: DetectorSettings) -> SplitConfig | None:
    """The merged-box split as the settings ask for it: the default SplitConfig, or None when `split_merged` is off."""
    from services.detector.split import DEFAULT_SPLIT

    return DEFAULT_SPLIT if s.split_merged else None


def load_model(s: DetectorSettings) -> tuple[Model | None, str]:
    """The detector, or None with the reason: the service then publishes valid=False Detections."""
    try:
        from services.detector.infer import Detector

        det = Detector(
            s.weights or None,
            backend=s.backend,
            threads=s.threads,
            imgsz=s.imgsz or None,
            conf=s.conf,
            iou=s.iou,
            spin_wait=s.spin_wait,
            refine=refine_config(s),
            split=split_config(s),
            tta=s.tta,
            merge_iou=s.merge_iou,
        )
        if det.backend == "torch":
            import torch

            torch.set_num_threads(s.threads)
        log.info("detector model %s (%s, imgsz %d)", det.weights, det.backend, det.imgsz)
        return det, ""
    except Exception as exc:  # no weights or no runtime: keep publishing, marked invalid
        log.error("detector model unavailable: %s", exc)
        return None, f"model unavailable: {exc}"[:200]


def main(argv: list[str] | None = None) -> int:
    s = load_settings(DetectorSettings, "detector", argv, description=__doc__)
    model, why = load_model(s)
    core = DetectorCore(model, max_batch=s.max_batch)
    with Node("detector", s) as node:
        node.detail = why
        # A fleet needs newest-per-vehicle, which one newest-only inbox over `*` cannot give: take a FIFO and
        # let the core keep each vehicle's latest.
        inbox = node.subscribe(
            "frame_c1", vehicle="*" if s.fleet else None, max_age_s=s.frame_max_age_s, newest_only=not s.fleet
        )
        pubs: dict[str, Publisher[Any]] = {}

        def step(now: float) -> None:
            items = inbox.drain()
            if not items:
                return
            node.freshness.seen("frame_c1", now)
            frames = []
            for key, frame in items:
                parsed = parse_key(key)
                frames.append((parsed[0] if parsed else s.vehicle, frame))
            for vehicle, det in core.update(frames):
                if vehicle not in pubs:
                    pubs[vehicle] = node.publisher("detections", vehicle)
                pubs[vehicle].put(det)
            node.metrics.update(core.metrics())
            node.detail = why or core.last_error
            if s.max_frames and core.frames >= s.max_frames:
                node.stop.set()

        node.spin(step, period_s=None, duration_s=s.duration_s or None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
