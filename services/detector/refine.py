"""Second pass: each confident, small or mid-sized first-pass box is measured again on a full-resolution crop
around it, and on that crop mirrored, and the box becomes the mean of the three measurements.

Why: at the 320 input a 640-pixel frame is halved, and small, far UGVs lose box precision (mAP@0.5:0.95). The
crop sees the UGV at up to 4x the first pass's scale; averaging three noisy measurements of the same box (the
mirrored crop is a near-independent one) is what buys the precision. The crop's box alone was no better than the
first pass's: measured on a tuning set (seed 1001) and checked on unseen seeds, see the model card.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from services.detector.metrics import box_iou

Forward = Callable[[np.ndarray], list[np.ndarray]]  # (B, 1, S, S) float batch -> per crop (n, 6) boxes, crop px


@dataclass(frozen=True)
class RefineConfig:
    conf: float = 0.25  # first-pass boxes at least this confident are refined; the rest pass through unchanged
    scales: tuple[float, ...] = (1.4,)  # one crop per scale, side = scale x the box's longer side (context) ...
    min_side: int = 32  # ... but never below this many source pixels
    size: int = 96  # the crop's network input (a multiple of 32; 128 scored the same at 1.8x the cost)
    match_iou: float = 0.5  # a crop box counts as the same UGV at this IoU with the first-pass box
    max_boxes: int = 16  # at most this many boxes per frame (the most confident) are refined
    # Only boxes the crop sees at least as sharply as the first pass did (longer side <= size / (scale x the
    # first pass's gain): 137 px in a 640 frame at 320 input, 68 px in a 320 frame). Refining the near, big boxes
    # too cost heading accuracy at close range (heading eval, detector boxes, seed 24: MAE 0.1393 unrefined,
    # 0.1484 refining every box, 0.1356 with this rule) for +0.006 mAP@0.5:0.95. False: any size.
    sharper_only: bool = True


def crop_windows(boxes: np.ndarray, shape: tuple[int, int], scale: float, min_side: int) -> np.ndarray:
    """Square windows (x0, y0, side) in source pixels around xyxy boxes, shifted to lie inside the image."""
    h, w = shape
    side = np.maximum(min_side, scale * np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1]))
    side = np.minimum(np.round(side), min(h, w)).astype(np.int64)
    cx, cy = (boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2
    x0 = np.clip(np.round(cx - side / 2), 0, w - side).astype(np.int64)
    y0 = np.clip(np.round(cy - side / 2), 0, h - side).astype(np.int64)
    return np.stack([x0, y0, side], 1)


def _crop(img: np.ndarray, win: np.ndarray, size: int) -> np.ndarray:
    x0, y0, s = (int(v) for v in win)
    c = img[y0 : y0 + s, x0 : x0 + s]
    return cv2.resize(c, (size, size), interpolation=cv2.INTER_LINEAR if s < size else cv2.INTER_AREA)


def _best_match(box: np.ndarray, cand: np.ndarray, min_iou: float) -> np.ndarray | None:
    if not len(cand):
        return None
    iou = box_iou(box[None, :4], cand[:, :4])[0]
    b = int(iou.argmax())
    return cand[b, :4] if iou[b] >= min_iou else None


def refine(
    imgs: list[np.ndarray],
    dets: list[np.ndarray],
    forward: Forward,
    cfg: RefineConfig,
    gains: list[float] | None = None,
) -> list[np.ndarray]:
    """Refine per-frame (n, 6) source-pixel boxes (sorted by score, as NMS leaves them) of grayscale frames;
    `gains`: each frame's first-pass scale (network input px per source px; 1.0 when not given). All crops of
    all frames and their mirrors go through the network as one batch."""
    jobs: list[tuple[int, int, np.ndarray]] = []  # (frame, box index, window)
    crops = []
    for f, (img, d) in enumerate(zip(imgs, dets, strict=True)):
        ok = d[:, 4] >= cfg.conf
        if cfg.sharper_only:
            gain = gains[f] if gains is not None else 1.0
            ok &= np.maximum(d[:, 2] - d[:, 0], d[:, 3] - d[:, 1]) <= cfg.size / (min(cfg.scales) * gain)
        sel = np.flatnonzero(ok)[: cfg.max_boxes]
        if not len(sel):
            continue
        for scale in cfg.scales:
            for i, win in zip(sel, crop_windows(d[sel, :4], img.shape[:2], scale, cfg.min_side), strict=True):
                jobs.append((f, int(i), win))
                crops.append(_crop(img, win, cfg.size))
    if not jobs:
        return dets
    batch = np.stack(crops)[:, None].astype(np.float32) / 255.0
    found = forward(np.concatenate([batch, batch[..., ::-1]]))
    n = len(jobs)
    out = [d.copy() for d in dets]
    meas: dict[tuple[int, int], list[np.ndarray]] = {}
    for j, (f, i, (x0, y0, s)) in enumerate(jobs):
        g = s / cfg.size
        plain, mirrored = found[j][:, :4].copy(), found[n + j][:, :4].copy()
        mirrored[:, [0, 2]] = cfg.size - mirrored[:, [2, 0]]
        box = out[f][i]
        got = meas.setdefault((f, i), [box[:4].copy()])
        for cand in (plain, mirrored):
            cand = cand * g + np.array([x0, y0, x0, y0], np.float32)
            m = _best_match(box, cand, cfg.match_iou)  # matched against the first pass's box, never a mean
            if m is not None:
                got.append(m)
    for (f, i), got in meas.items():
        out[f][i, :4] = np.mean(got, 0)
    return out


DEFAULT_REFINE = RefineConfig()  # frozen, so one shared instance is safe as a default
