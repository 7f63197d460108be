"""Heading service: Detections in, one HeadingEstimate per detector frame out (per tracked UGV, REP-103).

While detections keep coming each one is answered at once, carrying its frame_seq and stamp so latency traces
end to end; when they stop for `stale_age_s` the service keeps publishing, marked invalid, at `tick_hz`.
"""

from __future__ import annotations

import logging
from collections import OrderedDict

import numpy as np

from schemas.messages import Frame, HeadingEstimate
from services.heading.core import HeadingCore, Output, crop_path
from services.heading.settings import HeadingSettings
from services.runtime import Node, load_settings

log = logging.getLogger("heading")


def main(argv: list[str] | None = None) -> int:
    settings = load_settings(HeadingSettings, "heading", argv, description=__doc__)
    core = HeadingCore.from_settings(settings)
    core.warm()  # before the liveliness token: up means able to answer
    lag = core.lag()
    log.info(
        "model %s (%s features, %d member(s)); smoothing %s: ramp lag %.1f ms, 90%% step %.0f ms, "
        "overshoot %.0f%%, noise x%.2f",
        settings.weights or "shipped",
        core.predictor.model.features,
        core.predictor.members,
        settings.smoothing,
        lag.ramp_lag_ms,
        lag.step_90_ms,
        lag.overshoot_pct,
        lag.noise_ratio,
    )
    with Node("heading", settings) as node:
        inbox = node.subscribe("detections", max_age_s=settings.stale_age_s)
        # A crop model needs each detection's own frame: keep the last few C1 frames by sequence number.
        frames = node.subscribe("frame_c1", newest_only=False) if crop_path(settings) is not None else None
        recent: OrderedDict[int, np.ndarray] = OrderedDict()
        pub = node.publisher("heading")
        node.metrics.update(
            {
                "smoothing_ramp_lag_ms": lag.ramp_lag_ms,
                "smoothing_step90_ms": lag.step_90_ms,
                "smoothing_overshoot_pct": lag.overshoot_pct,
            }
        )
        state = {"next_idle": 0.0, "frames": 0}

        def publish(out: Output) -> None:
            pub.put(
                HeadingEstimate(
                    header=pub.header(valid=out.valid, stamp_ns=out.stamp_ns),
                    frame_seq=out.frame_seq,
                    targets=out.targets,
                )
            )

        def step(now: float) -> None:
            for _, frame in frames.drain() if frames is not None else []:
                image = _pixels(frame)
                if image is not None:
                    recent[frame.header.seq] = image
                while len(recent) > settings.frame_buffer:
                    recent.popitem(last=False)
            for _, det in inbox.drain():
                node.freshness.seen("detections", now)
                publish(core.update(det, now, recent.get(det.frame_seq)))
                state["frames"] += 1
            node.metrics["ann_ms"] = core.ann_ms_ema
            node.metrics["tracks"] = float(len(core.tracker.tracks))
            if frames is not None:
                node.metrics["crop_used"], node.metrics["crop_fallback"] = core.crop_used, core.crop_fallback
                node.metrics["pairs_split"] = core.pairs_split
            node.detail = f"{state['frames']} frames, {len(core.tracker.tracks)} tracks"
            if now >= state["next_idle"]:
                state["next_idle"] = now + 1.0 / settings.tick_hz
                idle = core.idle(now)
                if idle is not None:
                    publish(idle)
            if settings.max_frames and state["frames"] >= settings.max_frames:
                node.stop.set()

        node.spin(step, period_s=1.0 / settings.tick_hz, duration_s=settings.duration_s)
    return 0


def _pixels(frame: Frame) -> np.ndarray | None:
    if frame.encoding == "mono8" and len(frame.data) == frame.width * frame.height:
        return np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width)
    if frame.encoding == "jpeg":
        import cv2

        image = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_GRAYSCALE)
        return None if image is None else np.asarray(image)
    return None
