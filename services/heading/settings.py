"""Heading service settings: the model, the tracker, the smoothing filter and the staleness rule."""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from services.runtime.settings import NodeSettings

Prob = Annotated[float, Meta(ge=0.0, le=1.0)]


class HeadingSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    weights: str | None = None  # a heading checkpoint (JSON); default: services/heading/weights/heading.json
    # The crop model (.pt, crop.py): headings come from it whenever the detections' frame is at hand (the service
    # then subscribes to C1 frames); the box model above is the fallback. On by default: in 60 paired closed-loop
    # trials it lifted success from 0.683 to 0.783. `crop_weights` None: the shipped heading_crop.pt.
    crop: bool = True
    crop_weights: str | None = None
    # A crop model trained on refined boxes (`train heading-crop --refiner`) names its box refiner (refiner.py),
    # a second look at each box before it reads the crop; False leaves the refiner out, to measure what it buys.
    refiner: bool = True
    # Boxes the detector draws round two overlapping UGVs are split in two before tracking (pairs.py), whenever
    # the frame is at hand. `pairs_weights` None: the shipped heading_pairs.pt (none shipped: off).
    pairs: bool = True
    pairs_weights: str | None = None
    pairs_threshold: Prob | None = None  # the two-UGV probability a box is split at; None: the splitter's own
    frame_buffer: Annotated[int, Meta(ge=1, le=256)] = 8  # recent frames kept to meet their detections
    stale_age_s: Annotated[float, Meta(gt=0.0, le=60.0)] = 0.5  # no detections for this long → invalid output
    tick_hz: Annotated[float, Meta(gt=0.0, le=200.0)] = 10.0  # invalid estimates keep going out at this rate
    duration_s: Annotated[float, Meta(gt=0.0, le=1e6)] | None = None  # run this long, then exit
    max_frames: Annotated[int, Meta(ge=1)] | None = None  # exit after this many detection messages
    # Smoothing: alpha-beta (no standing lag on a steady turn), ema, or none. Measured lag goes in the status.
    # Off by default: the filter works in image terms and reads the UAV's own yaw as target motion, so in the
    # closed loop it overshot (10 trials, seed 40000: success 0.1 with alpha-beta, 0.8 without).
    smoothing: Literal["alpha_beta", "ema", "none"] = "none"
    alpha: Annotated[float, Meta(gt=0.0, le=1.0)] = 0.5
    beta: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.1
    nominal_rate_hz: Annotated[float, Meta(gt=0.0, le=1000.0)] = 30.0  # for the lag measurement
    # Tracker (ByteTrack-style thresholds).
    track_high: Prob = 0.5
    track_low: Prob = 0.1
    track_new: Prob = 0.6
    track_match_iou: Prob = 0.2
    track_max_missed: Annotated[int, Meta(ge=0, le=10000)] = 30
    track_min_hits: Annotated[int, Meta(ge=1, le=100)] = 2
    # The camera, needed only by models with calibrated features (`geo`); the sim's C1 by default.
    fov_deg: Annotated[float, Meta(gt=1.0, lt=179.0)] = 60.0
    pitch_deg: Annotated[float, Meta(ge=-90.0, le=90.0)] = 20.0
    camera_height_m: Annotated[float, Meta(ge=0.0, le=1000.0)] = 1.5
    mount_x_m: Annotated[float, Meta(ge=-10.0, le=10.0)] = 0.3
