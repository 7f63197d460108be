"""After NMS: a box that spans two overlapping UGVs is replaced by the two boxes it suppressed.

Two UGVs side by side overlap in C1, and the network then scores three boxes: one for each and their union, all
about as confident. The union overlaps each at IoU ~0.55, so NMS at 0.45 keeps the union alone. Downstream that
one box stands for two UGVs: the heading of either is off by the gap between them (seed 27, 800 frames: one such
union cost a 3.8 deg heading error, the set's RMSE 0.065 -> 0.130, and the other UGV went missing). A kept box is
split when two of the boxes it suppressed are nearly as confident, lie inside it, are distinct from each other
(IoU below the NMS threshold) and together cover it; a single UGV's part-boxes are far less confident than its
whole box (their objectness is trained towards their IoU with it), which is what `ratio` tells apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from services.detector.metrics import box_iou


@dataclass(frozen=True)
class SplitConfig:
    ratio: float = 0.7  # each part scores at least this share of the merged box's score
    inside: float = 0.9  # each part lies this much (share of its own area) inside the merged box
    cover: float = 0.85  # the two parts' union matches the merged box at this IoU
    part_iou: float = 0.75  # ... while each part matches it at most this (above: the same box again)
    # The two parts are two UGVs when they overlap at most this much; None: the NMS threshold. At close range
    # one UGV behind another can overlap it at IoU 0.45-0.6, and the service's NMS threshold (0.45) then keeps
    # the union whole (a seed-28 frame: parts at IoU 0.47). 0.6 fixed that frame and broke a seed-29 one, and
    # changed nothing on two tuning sets (detector model card, sixteenth session), so the default stays.
    distinct_iou: float | None = None


DEFAULT_SPLIT = SplitConfig()


def _inside(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The share of each xyxy box in `b` (M, 4) that lies inside the box `a` (4,)."""
    w = (np.minimum(a[2], b[:, 2]) - np.maximum(a[0], b[:, 0])).clip(0)
    h = (np.minimum(a[3], b[:, 3]) - np.maximum(a[1], b[:, 1])).clip(0)
    return w * h / ((b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1]) + 1e-9)


def split_merged(xyxy: np.ndarray, score: np.ndarray, keep: np.ndarray, iou: float, cfg: SplitConfig) -> np.ndarray:
    """Indices into score-sorted candidates `xyxy`/`score` after NMS kept `keep` at `iou`: each merged box
    replaced by its two parts, still sorted by score."""
    overlap = box_iou(xyxy[keep], xyxy)  # every kept box against every candidate, once
    free = np.ones(len(xyxy), bool)
    free[keep] = False  # a part must be a box NMS dropped
    distinct = iou if cfg.distinct_iou is None else cfg.distinct_iou
    out: list[int] = []
    for row, k in enumerate(keep):
        ov = overlap[row]
        part = free & (ov > iou) & (ov <= cfg.part_iou) & (_inside(xyxy[k], xyxy) >= cfg.inside)
        a, b = _distinct_pair(xyxy, np.flatnonzero(part & (score >= cfg.ratio * score[k])), distinct)
        if a < 0:
            out.append(int(k))
            continue
        union = np.r_[np.minimum(xyxy[a, :2], xyxy[b, :2]), np.maximum(xyxy[a, 2:], xyxy[b, 2:])]
        # A part that another kept box, about as confident, already stands for is no new UGV.
        rivals = [int(j) for j in keep if j != k and score[j] >= cfg.ratio * score[k]]
        clash = bool(rivals) and box_iou(xyxy[[a, b]], xyxy[rivals]).max() > iou
        if box_iou(xyxy[k][None], union[None])[0, 0] >= cfg.cover and not clash:
            out += [a, b]
        else:
            out.append(int(k))
    return np.asarray(sorted(out, key=lambda i: -score[i]), np.int64)


def _distinct_pair(xyxy: np.ndarray, cand: np.ndarray, iou: float) -> tuple[int, int]:
    """The most confident candidate and the most confident one distinct from it (IoU <= iou); (-1, -1) if none."""
    if len(cand) < 2:
        return -1, -1
    first = int(cand[0])  # candidates are sorted by score
    rest = cand[1:][box_iou(xyxy[first][None], xyxy[cand[1:]])[0] <= iou]
    return (first, int(rest[0])) if len(rest) else (-1, -1)
