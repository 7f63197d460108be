"""Heading logic, free of transport: detections in, one HeadingTarget per tracked UGV out.

Per Detections message: track the boxes (IoU + Kalman, stable IDs), turn each tracked UGV's measured box into
the model's features, predict its heading (numpy, microseconds), smooth it per track over time, and hand back
the targets. Staleness is judged by the caller's clock: no detections for `stale_age_s`, or detections that
arrive marked invalid, make the estimate invalid.
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from schemas.messages import Detections, HeadingTarget
from services.common.boxes import at_edge
from services.heading.baseline import Camera
from services.heading.features import NEEDS_CAMERA, box_features
from services.heading.model import Predictor
from services.heading.settings import HeadingSettings
from services.heading.smoothing import HeadingFilter, LagReport, measure_lag
from services.heading.tracker import Tracker, TrackerConfig

SHIPPED = Path(__file__).resolve().parent / "weights" / "heading.json"
SHIPPED_CROP = SHIPPED.with_name("heading_crop.pt")
SHIPPED_PAIRS = SHIPPED.with_name("heading_pairs.pt")


def crop_path(settings: HeadingSettings) -> Path | None:
    """The crop model these settings use, or None for the box model alone (crop off, or none shipped)."""
    if not settings.crop:
        return None
    if settings.crop_weights:
        return Path(settings.crop_weights)  # asked for by name: a missing file is an error when it loads
    return SHIPPED_CROP if SHIPPED_CROP.exists() else None


def pairs_path(settings: HeadingSettings, live: bool = True) -> Path | None:
    """The pair splitter these settings use, or None. `live`: the service's question, where the splitter needs
    the frame and so runs only beside a crop model; the offline tools (`live` False) hold every frame."""
    if not settings.pairs or (live and crop_path(settings) is None):
        return None
    if settings.pairs_weights:
        return Path(settings.pairs_weights)
    return SHIPPED_PAIRS if SHIPPED_PAIRS.exists() else None


@dataclass
class Output:
    targets: list[HeadingTarget]
    valid: bool
    frame_seq: int
    stamp_ns: int
    ann_ms: float = 0.0


@dataclass
class HeadingCore:
    settings: HeadingSettings
    predictor: Predictor
    tracker: Tracker = field(init=False)
    filters: dict[int, HeadingFilter] = field(default_factory=dict)
    last_seen_s: float | None = None
    last_valid: bool = False
    last_seq: int = 0
    last_stamp_ns: int = 0
    frames: int = 0
    ann_ms_ema: float = 0.0
    crop_used: int = 0  # frames whose headings came from the crop model
    crop_fallback: int = 0  # frames with a crop model but no matching image: the box model instead
    pairs_split: int = 0  # boxes round two UGVs split in two
    _crop: Any = None
    _crop_path: Path | None = None
    _pairs: Any = None
    _pairs_path: Path | None = None
    _crop_size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        s = self.settings
        self._crop_path = crop_path(s)  # once: the shipped file's existence is not a per-frame question
        self._pairs_path = pairs_path(s)
        self.tracker = Tracker(
            TrackerConfig(
                high=s.track_high,
                low=s.track_low,
                new_track=s.track_new,
                match_iou=s.track_match_iou,
                max_missed=s.track_max_missed,
                min_hits=s.track_min_hits,
            )
        )

    @classmethod
    def from_settings(cls, settings: HeadingSettings) -> HeadingCore:
        return cls(settings, Predictor.load(settings.weights or SHIPPED))

    def lag(self) -> LagReport:
        s = self.settings
        return measure_lag(s.smoothing, s.alpha, s.beta, s.nominal_rate_hz)

    def _camera(self, width: int, height: int) -> Camera | None:
        if self.predictor.model.features not in NEEDS_CAMERA:
            return None
        s = self.settings
        return Camera.from_fov(width, height, s.fov_deg, s.pitch_deg, s.camera_height_m, s.mount_x_m)

    def update(self, det: Detections, now_s: float, image: np.ndarray | None = None) -> Output:
        """One detector frame -> the targets seen in it (smoothed headings, stable track IDs). `image`: that
        frame's grayscale pixels, used only by a crop model."""
        self.frames += 1
        self.last_seen_s = now_s
        self.last_valid = det.header.valid
        self.last_seq, self.last_stamp_ns = det.frame_seq, det.header.stamp_ns
        boxes = np.array([b.bbox_xyxy_px for b in det.boxes], float).reshape(-1, 4)
        scores = np.array([b.confidence for b in det.boxes], float)
        if len(boxes) and image is not None and image.shape[:2] == (det.height, det.width):
            boxes, scores = self._split_pairs(image, boxes, scores)
        tracks = self.tracker.update(boxes, scores)
        live = {t.track_id for t in self.tracker.tracks}
        self.filters = {k: f for k, f in self.filters.items() if k in live}
        if not tracks:
            return Output([], det.header.valid, det.frame_seq, det.header.stamp_ns)
        crop_model = self._crop_model(det.width, det.height)  # loads on first use, outside the timed model call
        t0 = time.perf_counter()
        xyxy = np.array([t.box for t in tracks])
        mean, std = self._predict(xyxy, det, image, crop_model)
        ann_ms = (time.perf_counter() - t0) * 1000
        self.ann_ms_ema = ann_ms if self.frames == 1 else 0.9 * self.ann_ms_ema + 0.1 * ann_ms
        t_s = det.header.stamp_ns / 1e9
        out = []
        for track, box, heading, spread in zip(tracks, xyxy, mean, std, strict=True):
            f = self.filters.setdefault(
                track.track_id, HeadingFilter(self.settings.smoothing, self.settings.alpha, self.settings.beta)
            )
            smoothed = float(np.clip(f.update(float(heading), t_s), -180.0, 180.0))
            area = float((box[2] - box[0]) * (box[3] - box[1]) / (det.width * det.height))
            out.append(
                HeadingTarget(
                    track_id=track.track_id,
                    heading_deg=smoothed,
                    uncertainty_deg=float(min(max(spread, 0.0), 360.0)),
                    bbox_xyxy_px=(float(box[0]), float(box[1]), float(box[2]), float(box[3])),
                    area=float(min(max(area, 0.0), 1.0)),
                    at_edge=at_edge(box, det.width, det.height),
                    confidence=float(min(max(track.confidence, 0.0), 1.0)),
                )
            )
        return Output(out, det.header.valid, det.frame_seq, det.header.stamp_ns, ann_ms)

    def warm(self) -> None:
        """Load the crop model now (torch + ONNX Runtime: seconds on a busy CPU), so a service that says it is up
        can answer its first frame at once and a stop signal is never held up behind an import."""
        if self._crop is None and self._crop_path is not None:
            load = importlib.import_module("services.heading.crop").load_crop
            self._crop = load(self._crop_path, None, refiner=self.settings.refiner)
        if self._pairs is None and self._pairs_path is not None:
            self._pairs = importlib.import_module("services.heading.pairs").load_splitter(self._pairs_path)
            if self.settings.pairs_threshold is not None:
                self._pairs.threshold = self.settings.pairs_threshold

    def _split_pairs(self, image: np.ndarray, boxes: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each box round two UGVs replaced by the two, so each gets its own track (pairs.py)."""
        self.warm()
        if self._pairs is None:
            return boxes, scores
        out = self._pairs.split(image, np.c_[boxes, scores])
        self.pairs_split += len(out) - len(boxes)
        return out[:, :4], out[:, 4]

    def _crop_model(self, width: int, height: int) -> Any:
        """The crop model (crop.py; ONNX Runtime, torch to load it), loaded on first use unless `warm` ran, with
        the camera for this frame size; imported by name so the box-only path never needs torch."""
        self.warm()
        if self._crop is not None and self._crop_size != (width, height):
            s = self.settings
            self._crop.camera = Camera.from_fov(width, height, s.fov_deg, s.pitch_deg, s.camera_height_m, s.mount_x_m)
            self._crop_size = (width, height)
        return self._crop

    def _predict(
        self, xyxy: np.ndarray, det: Detections, image: np.ndarray | None, crop_model: Any
    ) -> tuple[np.ndarray, np.ndarray]:
        if crop_model is not None and image is not None and image.shape[:2] == (det.height, det.width):
            mod = importlib.import_module("services.heading.crop")
            xyxy = crop_model.read_boxes(image, xyxy)  # what the heading is read from; the tracked box is published
            crops = np.stack([crop_model.cut(image, b) for b in xyxy])
            n = len(xyxy)
            size = mod.ImageSize(np.full(n, float(det.width)), np.full(n, float(det.height)))
            self.crop_used += 1
            return np.asarray(crop_model.predict(crops, xyxy, size), float), np.zeros(n)
        if crop_model is not None:
            self.crop_fallback += 1
        x = box_features(
            xyxy, det.width, det.height, self.predictor.model.features, self._camera(det.width, det.height)
        )
        return self.predictor.predict(x)

    def stale(self, now_s: float) -> bool:
        return self.last_seen_s is None or now_s - self.last_seen_s > self.settings.stale_age_s

    def idle(self, now_s: float) -> Output | None:
        """The estimate to publish when no detections came this tick: an invalid one once they are stale."""
        if not self.stale(now_s):
            return None
        return Output([], False, self.last_seq, time.time_ns())
