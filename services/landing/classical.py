"""A classical pad detector, the baseline PadNet was measured against (MODEL_CARD.md has the numbers).

The pad is a dark square inside a bright border with a bright ring and 'H'. Candidates are convex quadrilaterals
among the contours of an Otsu threshold (the dark interior and the bright border both give one); each is
perspective-warped to a canonical square and scored by normalised cross-correlation against the pad layout at 0
and 90 degrees (the 'H' is symmetric under 180). Decoys share the colours but not the layout, so they score low.
It needs the whole outline in view: a pad cut by the image edge has no quadrilateral.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

CANON = 48


def pad_template(side: int = CANON) -> NDArray[np.float32]:
    """The pad's layout (the sim's texture, drawn at `side` pixels): dark field, bright border, ring and 'H'."""
    t = 512
    img = np.full((t, t), 30, np.uint8)
    c = t // 2
    cv2.circle(img, (c, c), int(t * 0.42), 235, thickness=int(t * 0.05))
    w, h, k = int(t * 0.16), int(t * 0.24), int(t * 0.06)
    cv2.rectangle(img, (c - w, c - h), (c - w + k, c + h), 235, -1)
    cv2.rectangle(img, (c + w - k, c - h), (c + w, c + h), 235, -1)
    cv2.rectangle(img, (c - w, c - k // 2), (c + w, c + k // 2), 235, -1)
    cv2.rectangle(img, (0, 0), (t - 1, t - 1), 235, thickness=int(t * 0.02))
    return cv2.resize(img, (side, side), interpolation=cv2.INTER_AREA).astype(np.float32)


def _zn(a: NDArray[np.float32]) -> NDArray[np.float32]:
    a = a - a.mean()
    return a / (float(np.linalg.norm(a)) + 1e-6)


@dataclass(frozen=True)
class PadDetection:
    visible: bool
    score: float  # best NCC in [-1, 1]
    cx: float = 0.0  # pixels
    cy: float = 0.0
    width_px: float = 0.0  # side length of the pad's quadrilateral


class ClassicalDetector:
    """Candidates from two cues, verified by one template score.

    Cues: (1) convex quadrilaterals among the contours of the Canny edge map (the pad's dark square against the
    UGV's top plate), giving centre, side and yaw; (2) Hough circles (the pad's ring), giving centre and side, with
    the yaw searched. Each candidate's patch is rotated upright, resampled to a canonical square and scored by
    normalised cross-correlation with the pad layout.
    """

    def __init__(self, threshold: float = 0.5, min_side_px: float = 12.0, angles: int = 12) -> None:
        self.threshold = threshold
        self.min_side_px = min_side_px
        m = CANON // 12
        self._margin = m
        self._template = _zn(pad_template()[m:-m, m:-m].copy())
        self._angles = [180.0 * k / angles for k in range(angles)]  # the layout repeats every 180 degrees

    def _quads(self, gray: NDArray[np.uint8]) -> list[tuple[float, float, float, list[float]]]:
        edges = cv2.Canny(cv2.GaussianBlur(gray, (3, 3), 0), 40, 120)
        edges = cv2.dilate(edges, np.ones((2, 2), np.uint8))
        out = []
        contours, _ = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        for c in contours:
            if cv2.contourArea(c) < self.min_side_px**2:
                continue
            approx = cv2.approxPolyDP(c, 0.05 * cv2.arcLength(c, True), True)
            if len(approx) != 4 or not cv2.isContourConvex(approx):
                continue
            (cx, cy), (w, h), ang = cv2.minAreaRect(approx)
            if min(w, h) < self.min_side_px or max(w, h) > 1.3 * min(w, h):
                continue
            side = float(np.sqrt(cv2.contourArea(approx)))
            out.append((float(cx), float(cy), side, [ang, ang + 90.0]))
        return out

    def _circles(self, gray: NDArray[np.uint8]) -> list[tuple[float, float, float, list[float]]]:
        h, w = gray.shape
        found = cv2.HoughCircles(
            cv2.GaussianBlur(gray, (5, 5), 1.0),
            cv2.HOUGH_GRADIENT,
            dp=1.5,
            minDist=self.min_side_px,
            param1=120,
            param2=28,
            minRadius=int(self.min_side_px * 0.42),
            maxRadius=int(0.42 * max(h, w)),
        )
        if found is None:
            return []
        return [(float(x), float(y), float(r) / 0.42, self._angles) for x, y, r in found[0][:12]]

    def _score(self, gray: NDArray[np.uint8], cx: float, cy: float, side: float, angle: float) -> float:
        scale = CANON / side
        rot = cv2.getRotationMatrix2D((cx, cy), angle, scale)
        rot[:, 2] += (CANON / 2 - cx, CANON / 2 - cy)
        patch = cv2.warpAffine(gray, rot, (CANON, CANON), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_REPLICATE)
        m = self._margin
        return float((_zn(patch[m:-m, m:-m].astype(np.float32)) * self._template).sum())

    def detect(self, gray: NDArray[np.uint8]) -> PadDetection:
        best = PadDetection(False, -1.0)
        for cx, cy, side, angles in self._quads(gray) + self._circles(gray):
            s = max(self._score(gray, cx, cy, side, a) for a in angles)
            if s > best.score:
                best = PadDetection(s >= self.threshold, s, cx, cy, side)
        return best
