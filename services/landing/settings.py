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
    max_age_s: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.3  # a frame older than this gives an invalid output
    period_s: Annotated[float, Meta(gt=0.0, le=10.0)] = 0.1  # without frames, publish invalid at this period
    max_frames: Annotated[int, Meta(ge=0)] = 0  # stop after this many frames (0 = never), for tests
    duration_s: Annotated[float, Meta(ge=0.0)] = 0.0  # stop after this long (0 = never)
