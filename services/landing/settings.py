"""Settings of the landing service."""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from services.runtime import NodeSettings


class LandingSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    method: Literal["learned", "classical"] = "learned"
    weights: str = ""  # PadNet checkpoint; empty = the shipped services/landing/weights/padnet.pt
    backend: Literal["onnx", "torch"] = "onnx"
    threshold: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.5  # learned: visibility probability
    threads: Annotated[int, Meta(ge=1, le=16)] = 1
    # Off the frame-to-command path: yield the cores to the detector when they contend (bench latency p50
    # 21.5 -> 19.4 ms, p99 45 -> 28 ms on 2 cores). Its own ~4 ms a frame still fits in the gaps.
    nice: Annotated[int, Meta(ge=0, le=19)] = 10
    max_age_s: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.3  # a frame older than this gives an invalid output
    period_s: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.1  # without frames, publish invalid at this period
    max_frames: Annotated[int, Meta(ge=0)] = 0  # stop after this many frames (0 = never), for tests
    duration_s: Annotated[float, Meta(ge=0.0)] = 0.0  # stop after this long (0 = never)
