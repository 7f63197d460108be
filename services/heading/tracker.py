"""Multi-UGV tracking by IoU and a constant-velocity Kalman filter, in the spirit of ByteTrack.

Every detection is used: confident ones first against every track (including lost ones, so a UGV that was
hidden for a few frames gets its ID back), then the low-confidence leftovers against the tracks still unmatched
(a partly occluded UGV often scores low), each round solved as an assignment (scipy's Hungarian). Lost tracks
keep coasting on their velocity, which is what carries two UGVs' IDs through a crossing. Only a confident,
unmatched detection starts a track; a track is reported once it has been seen `min_hits` times.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box in a (N, 4) with every box in b (M, 4), xyxy."""
    a, b = a.reshape(-1, 4), b.reshape(-1, 4)
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area_a = np.prod(a[:, 2:] - a[:, :2], axis=1)
    area_b = np.prod(b[:, 2:] - b[:, :2], axis=1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-9), 0.0)


class BoxKalman:
    """State [cx, cy, w, h, vcx, vcy, vw, vh] in pixels and pixels per frame; noise scales with box height
    (ByteTrack's weights), so far and near UGVs are treated alike."""

    POS_STD = 1.0 / 20
    VEL_STD = 1.0 / 160

    def __init__(self, xyxy: np.ndarray) -> None:
        z = self._measure(xyxy)
        self.x = np.concatenate([z, np.zeros(4)])
        s = (
            np.array(
                [
                    2 * self.POS_STD,
                    2 * self.POS_STD,
                    2 * self.POS_STD,
                    2 * self.POS_STD,
                    10 * self.VEL_STD,
                    10 * self.VEL_STD,
                    10 * self.VEL_STD,
                    10 * self.VEL_STD,
                ]
            )
            * z[3]
        )
        self.P = np.diag(s**2)
        self.F = np.eye(8)
        self.F[:4, 4:] = np.eye(4)
        self.H = np.eye(4, 8)

    @staticmethod
    def _measure(xyxy: np.ndarray) -> np.ndarray:
        x1, y1, x2, y2 = np.asarray(xyxy, float)
        return np.array([(x1 + x2) / 2, (y1 + y2) / 2, max(x2 - x1, 1.0), max(y2 - y1, 1.0)])

    def predict(self) -> None:
        h = self.x[3]
        q = np.r_[np.full(4, self.POS_STD * h), np.full(4, self.VEL_STD * h)] ** 2
        self.x = self.F @ self.x
        self.x[2:4] = np.maximum(self.x[2:4], 1.0)
        self.P = self.F @ self.P @ self.F.T + np.diag(q)

    def update(self, xyxy: np.ndarray) -> None:
        z = self._measure(xyxy)
        r = np.full(4, self.POS_STD * z[3]) ** 2
        s = self.H @ self.P @ self.H.T + np.diag(r)
        k = self.P @ self.H.T @ np.linalg.inv(s)
        self.x = self.x + k @ (z - self.H @ self.x)
        self.P = (np.eye(8) - k @ self.H) @ self.P

    def box(self) -> np.ndarray:
        cx, cy, w, h = self.x[:4]
        return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


@dataclass
class Track:
    track_id: int
    kf: BoxKalman
    box: np.ndarray  # the last measured box (features come from measurements, not from the filter)
    score: float
    confidence: float = 0.0  # EMA of the matched scores (TrackerConfig.confidence_alpha); the first score at start
    hits: int = 1
    missed: int = 0  # frames since the last match
    matched_now: bool = True
    det_index: int = -1  # index of this frame's detection, -1 when coasting

    @property
    def lost(self) -> bool:
        return self.missed > 0


@dataclass
class TrackerConfig:
    high: float = 0.5  # detections at or above this take part in the first round
    low: float = 0.1  # below this a detection is ignored
    new_track: float = 0.6  # an unmatched detection must score this to start a track
    match_iou: float = 0.2  # first round: IoU against the predicted box
    low_iou: float = 0.5  # second round, stricter
    max_missed: int = 30  # frames a lost track is kept
    min_hits: int = 2  # matches before a track is reported
    confidence_alpha: float = 0.3  # weight of each new score in a track's confidence


@dataclass
class Tracker:
    config: TrackerConfig = field(default_factory=TrackerConfig)
    tracks: list[Track] = field(default_factory=list)
    next_id: int = 1
    frames: int = 0

    def update(self, boxes: np.ndarray, scores: np.ndarray) -> list[Track]:
        """One frame's detections (N, 4) xyxy and (N,) scores -> the confirmed tracks matched this frame."""
        cfg = self.config
        boxes = np.asarray(boxes, float).reshape(-1, 4)
        scores = np.asarray(scores, float).reshape(-1)
        self.frames += 1
        for t in self.tracks:
            t.kf.predict()
            t.matched_now, t.det_index = False, -1
        high = [i for i in range(len(boxes)) if scores[i] >= cfg.high]
        low = [i for i in range(len(boxes)) if cfg.low <= scores[i] < cfg.high]
        left_tracks = self._associate(list(range(len(self.tracks))), high, boxes, scores, cfg.match_iou)
        unmatched_high = [i for i in high if not any(t.det_index == i for t in self.tracks)]
        self._associate([k for k in left_tracks if not self.tracks[k].lost], low, boxes, scores, cfg.low_iou)
        for i in unmatched_high:
            if scores[i] >= cfg.new_track:
                self._start(boxes[i], float(scores[i]), i)
        for t in self.tracks:
            if not t.matched_now:
                t.missed += 1
        # A tentative track that misses is dropped at once; a confirmed one coasts up to max_missed frames.
        self.tracks = [t for t in self.tracks if t.missed <= (cfg.max_missed if t.hits >= cfg.min_hits else 0)]
        return [t for t in self.tracks if t.matched_now and t.hits >= cfg.min_hits]

    def _associate(
        self, track_idx: list[int], det_idx: list[int], boxes: np.ndarray, scores: np.ndarray, min_iou: float
    ) -> list[int]:
        """Match tracks to detections by IoU with the predicted boxes; returns the tracks left unmatched."""
        if not track_idx or not det_idx:
            return track_idx
        predicted = np.array([self.tracks[k].kf.box() for k in track_idx])
        iou = iou_matrix(predicted, boxes[det_idx])
        rows, cols = linear_sum_assignment(1.0 - iou)
        matched = set()
        for r, c in zip(rows, cols, strict=True):
            if iou[r, c] < min_iou:
                continue
            t = self.tracks[track_idx[r]]
            i = det_idx[c]
            t.kf.update(boxes[i])
            t.box, t.score, t.det_index, t.matched_now = boxes[i].copy(), float(scores[i]), i, True
            a = self.config.confidence_alpha
            t.confidence = (1.0 - a) * t.confidence + a * t.score
            t.hits += 1
            t.missed = 0
            matched.add(track_idx[r])
        return [k for k in track_idx if k not in matched]

    def _start(self, box: np.ndarray, score: float, det_index: int) -> None:
        t = Track(self.next_id, BoxKalman(box), box.copy(), score, confidence=score, det_index=det_index)
        # The first frame's detections are confirmed at once: there is no earlier frame to agree with.
        if self.frames == 1:
            t.hits = self.config.min_hits
        self.tracks.append(t)
        self.next_id += 1
