"""Collision logic without transport: a C1 frame in, a CollisionRisk out; invalid when the input is stale.

A stale or undecodable frame, or no frame for `max_age_s`, gives `valid=False` with probability 1.0 and steering
0: a consumer that ignores `valid` still slows down instead of flying on an old "all clear".
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from schemas.messages import CollisionRisk, Frame, Header
from services.common.frames import decode_gray


class Predictor(Protocol):
    def predict(self, gray: NDArray[np.uint8]) -> tuple[float, float]: ...


class CollisionCore:
    def __init__(self, predictor: Predictor, source: str = "collision", max_age_s: float = 0.3) -> None:
        self.predictor = predictor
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

    def update(self, frame: Frame, now_ns: int) -> CollisionRisk:
        """Run the model on one C1 frame (a frame already older than `max_age_s` is not run, only reported)."""
        self.last_frame_seq = frame.header.seq
        fresh = frame.header.valid and frame.camera == "c1" and now_ns - frame.header.stamp_ns <= self.max_age_ns
        gray = decode_gray(frame) if fresh else None
        if gray is None:
            self.rejected += 1
            return self.invalid(now_ns)
        self.last_input_ns = now_ns
        self.frames += 1
        steering, prob = self.predictor.predict(gray)
        return CollisionRisk(
            header=self._header(now_ns, True),
            frame_seq=frame.header.seq,
            probability=min(1.0, max(0.0, prob)),
            steering=min(1.0, max(-1.0, steering)),
        )

    def stale(self, now_ns: int) -> bool:
        return self.last_input_ns is None or now_ns - self.last_input_ns > self.max_age_ns

    def invalid(self, now_ns: int) -> CollisionRisk:
        return CollisionRisk(
            header=self._header(now_ns, False), frame_seq=self.last_frame_seq, probability=1.0, steering=0.0
        )
