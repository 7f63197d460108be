"""The paper's augmentations for grayscale frames with boxes: flips, small rotations, brightness, small translations.

Boxes are (N, 4) xyxy pixels and move with the image: a rotated box becomes the axis-aligned box of its rotated
corners (slightly larger than the object's true box — the usual compromise), and boxes pushed mostly out of
the frame are dropped (`keep` says which). Headings (REP-103 bearings, degrees), when given, follow the image: a
horizontal flip mirrors the scene left-right, so a bearing θ becomes −θ; vertical flips, rotations and
translations leave them unchanged (the paper applies them to the image only, so they are approximations there).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Boxes = NDArray[np.float64]


@dataclass(frozen=True)
class AugmentConfig:
    hflip: float = 0.5  # probability
    vflip: float = 0.0  # the paper flips vertically too; off by default (a forward camera has the floor below)
    degrees: float = 3.0  # rotation uniform in +-degrees
    translate: float = 0.05  # shift uniform in +-share of the image size
    brightness: float = 0.25  # gain uniform in [1 - b, 1 + b]
    min_visible: float = 0.3  # keep a box when at least this share of its area stays inside the image


def hflip(img: NDArray[np.uint8], boxes: Boxes) -> tuple[NDArray[np.uint8], Boxes]:
    w = img.shape[1]
    out = boxes.copy()
    out[:, 0], out[:, 2] = w - boxes[:, 2], w - boxes[:, 0]
    return np.ascontiguousarray(img[:, ::-1]), out


def vflip(img: NDArray[np.uint8], boxes: Boxes) -> tuple[NDArray[np.uint8], Boxes]:
    h = img.shape[0]
    out = boxes.copy()
    out[:, 1], out[:, 3] = h - boxes[:, 3], h - boxes[:, 1]
    return np.ascontiguousarray(img[::-1]), out


def brightness(img: NDArray[np.uint8], gain: float) -> NDArray[np.uint8]:
    return cv2.convertScaleAbs(img, alpha=gain)


def affine(
    img: NDArray[np.uint8], boxes: Boxes, degrees: float, dx: float, dy: float
) -> tuple[NDArray[np.uint8], Boxes]:
    """Rotate by `degrees` (counter-clockwise on screen) about the image centre, then shift by (dx, dy) pixels."""
    h, w = img.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), degrees, 1.0)
    m[:, 2] += (dx, dy)
    out = cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    if len(boxes) == 0:
        return out, boxes.copy()
    x1, y1, x2, y2 = boxes.T
    corners = np.stack([np.stack([x1, y1], 1), np.stack([x2, y1], 1), np.stack([x2, y2], 1), np.stack([x1, y2], 1)], 1)
    moved = corners @ m[:, :2].T + m[:, 2]  # (N, 4, 2)
    return out, np.concatenate([moved.min(axis=1), moved.max(axis=1)], axis=1)


def clip(boxes: Boxes, w: int, h: int, min_visible: float) -> tuple[Boxes, NDArray[np.bool_]]:
    area = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    out = boxes.copy()
    out[:, [0, 2]] = out[:, [0, 2]].clip(0, w)
    out[:, [1, 3]] = out[:, [1, 3]].clip(0, h)
    inside = (out[:, 2] - out[:, 0]) * (out[:, 3] - out[:, 1])
    keep = (inside > 0) & (inside >= min_visible * np.maximum(area, 1e-9))
    return out, keep


def augment(
    img: NDArray[np.uint8],
    boxes: Boxes,
    rng: np.random.Generator,
    cfg: AugmentConfig | None = None,
    headings: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.uint8], Boxes, NDArray[np.bool_], NDArray[np.float64] | None]:
    """One random draw of every augmentation. Returns (image, boxes clipped, keep mask, headings); index the
    boxes (and any per-box labels) with `keep`."""
    cfg = cfg or AugmentConfig()
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    head = None if headings is None else np.asarray(headings, np.float64).copy()
    h, w = img.shape[:2]
    if rng.random() < cfg.hflip:
        img, boxes = hflip(img, boxes)
        head = None if head is None else -head
    if rng.random() < cfg.vflip:
        img, boxes = vflip(img, boxes)
    deg = float(rng.uniform(-cfg.degrees, cfg.degrees)) if cfg.degrees > 0 else 0.0
    dx, dy = (rng.uniform(-cfg.translate, cfg.translate, 2) * (w, h)) if cfg.translate > 0 else (0.0, 0.0)
    if deg or dx or dy:
        img, boxes = affine(img, boxes, deg, float(dx), float(dy))
    if cfg.brightness > 0:
        img = brightness(img, float(rng.uniform(1 - cfg.brightness, 1 + cfg.brightness)))
    boxes, keep = clip(boxes, w, h, cfg.min_visible)
    return img, boxes, keep, head
