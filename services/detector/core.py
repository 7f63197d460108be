"""Transport-free detector logic: frames in (from one vehicle or a fleet), one Detections per frame taken out.

Newest-only per vehicle: of the frames that queued up since the last step, only each vehicle's latest is run and
the rest are counted as skipped, so the detector never works on stale frames. The taken frames go through the
model as one batch. A frame that cannot be decoded, or a model that is missing or fails, still gets its
Detections, marked valid=False, so consumers see the detector alive but blind instead of silent.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from schemas.messages import Box, Detections, Frame, Header
from services.common.frames import decode_gray

log = logging.getLogger(__name__)
GrayImage = npt.NDArray[np.uint8]
BoxArray = npt.NDArray[np.float32]  # (n, 6): x1, y1, x2, y2, score, class in source pixels
Model = Callable[[list[GrayImage]], list[BoxArray]]


def to_boxes(arr: BoxArray) -> list[Box]:
    return [
        Box(
            bbox_xyxy_px=(float(b[0]), float(b[1]), float(b[2]), float(b[3])),
            confidence=float(min(max(b[4], 0.0), 1.0)),
            class_id=int(b[5]),
        )
        for b in arr[:256]
    ]


class DetectorCore:
    def __init__(
        self,
        model: Model | None,
        source: str = "detector",
        max_batch: int = 8,
        clock_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.model = model
        self.source = source
        self.max_batch = max_batch
        self.clock_ns = clock_ns
        self.seq: dict[str, int] = {}
        self.frames = 0
        self.skipped = 0
        self.invalid = 0
        self.batches = 0
        self.last_error = ""
        self._ms: deque[float] = deque(maxlen=100)
        self._age_ms: deque[float] = deque(maxlen=100)

    def update(self, frames: Sequence[tuple[str, Frame]]) -> list[tuple[str, Detections]]:
        """frames: (vehicle, Frame) in arrival order -> (vehicle, Detections) for each frame taken."""
        newest: dict[str, Frame] = {}
        for vehicle, frame in frames:
            if vehicle in newest:
                self.skipped += 1
            newest[vehicle] = frame
        taken = list(newest.items())
        out: list[tuple[str, Detections]] = []
        for k in range(0, len(taken), self.max_batch):
            out += self._run(taken[k : k + self.max_batch])
        return out

    def _run(self, batch: list[tuple[str, Frame]]) -> list[tuple[str, Detections]]:
        t0 = time.perf_counter()
        images = [decode_gray(f) for _, f in batch]
        good = [i for i, im in enumerate(images) if im is not None]
        results: dict[int, BoxArray] = {}
        if self.model is not None and good:
            try:
                dets = self.model([images[i] for i in good])  # type: ignore[misc]
                results = dict(zip(good, dets, strict=True))
            except Exception as exc:  # a failing model must not stop the stream: mark the outputs invalid
                self.last_error = f"model failed: {exc}"[:200]
                log.exception("detector model failed on a batch of %d", len(good))
        ms = (time.perf_counter() - t0) * 1e3
        self.batches += 1
        self._ms.append(ms)
        now = self.clock_ns()
        out = []
        for i, (vehicle, frame) in enumerate(batch):
            self.frames += 1
            valid = i in results
            self.invalid += not valid
            self._age_ms.append(max(0.0, (now - frame.header.stamp_ns) / 1e6))
            seq = self.seq.get(vehicle, 0)
            self.seq[vehicle] = seq + 1
            out.append(
                (
                    vehicle,
                    Detections(
                        header=Header(stamp_ns=now, seq=seq, source=self.source, valid=valid and frame.header.valid),
                        frame_seq=frame.header.seq,
                        width=frame.width,
                        height=frame.height,
                        boxes=to_boxes(results[i]) if valid else [],
                        latency_ms=min(ms, 1e6),
                    ),
                )
            )
        return out

    def metrics(self) -> dict[str, float]:
        ms = sorted(self._ms)
        age = sorted(self._age_ms)
        return {
            "latency_ms_last": self._ms[-1] if self._ms else 0.0,
            "latency_ms_p50": ms[len(ms) // 2] if ms else 0.0,
            "latency_ms_max": ms[-1] if ms else 0.0,
            "frame_age_ms_p50": age[len(age) // 2] if age else 0.0,
            "frames": float(self.frames),
            "skipped": float(self.skipped),
            "invalid": float(self.invalid),
            "batches": float(self.batches),
        }
