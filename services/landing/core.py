"""Landing logic without transport: a C2 frame in, a LandingStatus out; invalid when the input is stale.

Invalid outputs say `pad_visible=False` with confidence 0, so a consumer that ignores `valid` never descends on
an old confirmation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from schemas.messages import Frame, Header, LandingStatus
from services.common.frames import decode_gray


@dataclass(frozen=True)
class Estimate:
    visible: bool
    confidence: float
    offset_x: float = 0.0
    offset_y: float = 0.0
    size: float = 0.0


class Estimator(Protocol):
    def estimate(self, gray: NDArray[np.uint8]) -> Estimate: ...


def _clip(v: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, float(v)))


class LandingCore:
    def __init__(self, estimator: Estimator, source: str = "landing", max_age_s: float = 0.3) -> None:
        self.estimator = estimator
        self.source = source
        self.max_age_ns = int(max_age_s * 1e9)
        self.seq = 0
        self.last_frame_seq = 0
        self.last_input_ns: int | None = None
        self.frames = 0
        self.rejected = 0

    def _header(self, now_ns: int, valid: bool) -> Header:
        h = Header(stamp_ns=now_ns, seq=self.seq, source=self.source, valid=valid)
        self.seq += 1
        return h

    def update(self, frame: Frame, now_ns: int) -> LandingStatus:
        """Look for the pad in one C2 frame (a frame already older than `max_age_s` is reported, not run)."""
        self.last_frame_seq = frame.header.seq
        fresh = frame.header.valid and frame.camera == "c2" and now_ns - frame.header.stamp_ns <= self.max_age_ns
        gray = decode_gray(frame) if fresh else None
        if gray is None:
            self.rejected += 1
            return self.invalid(now_ns)
        self.last_input_ns = now_ns
        self.frames += 1
        e = self.estimator.estimate(gray)
        return LandingStatus(
            header=self._header(now_ns, True),
            frame_seq=frame.header.seq,
            pad_visible=bool(e.visible),
            confidence=_clip(e.confidence, 0.0, 1.0),
            offset_x=_clip(e.offset_x, -1.0, 1.0) if e.visible else 0.0,
            offset_y=_clip(e.offset_y, -1.0, 1.0) if e.visible else 0.0,
            size=_clip(e.size, 0.0, 1.0) if e.visible else 0.0,
        )

    def stale(self, now_ns: int) -> bool:
        return self.last_input_ns is None or now_ns - self.last_input_ns > self.max_age_ns

    def invalid(self, now_ns: int) -> LandingStatus:
        return LandingStatus(
            header=self._header(now_ns, False), frame_seq=self.last_frame_seq, pad_visible=False, confidence=0.0
        )
