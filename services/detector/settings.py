"""Detector service settings (flags, env UAVUGV_DETECTOR_*, or a config file; see services.runtime.settings)."""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from services.runtime import NodeSettings


class DetectorSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    weights: str = ""  # .onnx or .pt; empty: the shipped ONNX model
    backend: Literal["auto", "onnx", "torch"] = "auto"
    threads: Annotated[int, Meta(ge=1, le=64)] = 2
    # ONNX Runtime's worker threads busy-wait between runs (its default). On a small CPU shared with the other
    # services that burns a core they need; false lets them sleep.
    spin_wait: bool = True
    imgsz: Annotated[int, Meta(ge=0, le=4096, multiple_of=32)] = 0  # 0: the model's own input size
    conf: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.25
    iou: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.45
    # The second pass on a full-resolution crop around each box at least refine_conf confident (refine.py): on
    # unseen seeds +0.03 mAP@0.5:0.95, but ~60 % more detector time with four UGVs in view (bench detector: 13.4
    # -> 21.8 ms) and frame-to-command p50 22 -> 27 ms (bench latency), past both latency targets on a 2-core
    # CPU. Off in the live service by default; `eval detector` and `eval heading` measure with it on (the heading
    # tools take `--no-second-pass` to read the boxes the live service gives: heading v8 meets #5's three targets
    # on 7 of the 14 held-out sets without it, 9 with it, per the heading card).
    refine: bool = False
    refine_conf: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.25
    # A box spanning two overlapping UGVs is replaced by the two boxes it suppressed (split.py): costs a few
    # array operations per kept box.
    split_merged: bool = True
    # Merge-NMS: each kept box the score-weighted mean of the candidates overlapping it at IoU > merge_iou (0: off).
    # Costs an IoU matrix per frame; buys box precision (mAP@0.5:0.95), not recall (detector HISTORY.md, 26th session).
    merge_iou: Annotated[float, Meta(ge=0.0, lt=1.0)] = 0.0
    # The first pass also on the mirrored frame, both views' candidates in one NMS: more of the hidden and cut-off
    # UGVs found, at twice the network time (detector HISTORY.md, twenty-sixth session).
    tta: bool = False
    fleet: bool = False  # take every vehicle's C1 frames (a ground station), newest per vehicle, batched
    max_batch: Annotated[int, Meta(ge=1, le=64)] = 8
    frame_max_age_s: Annotated[float, Meta(gt=0.0, le=60.0)] = 1.0
    max_frames: Annotated[int, Meta(ge=0)] = 0  # stop after this many frames (0: run until stopped)
    duration_s: Annotated[float, Meta(ge=0.0)] = 0.0  # stop after this long (0: run until stopped)
