"""Box features for the heading network.

`paper` is exactly the paper's vector [cx, cy, A, alpha]: centre over the image size, area over the image area,
alpha = height / width (height over width: easy to get backwards). The richer sets are options measured against
it (see MODEL_CARD.md):

- `box`: the paper's four plus the corners and the width and height, all normalised (10 features);
- `geo`: `box` plus the geometric baseline's bearing (`bearing_g`, from the UAV centre), the camera-ray bearings
  of the box centre, its left and right edges and its bottom centre, and log-area (16 features). This one needs
  the camera's intrinsics, pitch, height and mount, like the baseline. With `residual` models the network only
  predicts the correction to `bearing_g`.

Standardisation (z-scores fitted on the training split, stored in the checkpoint) is a separate switch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from services.heading.baseline import Camera

FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "paper": ("cx", "cy", "area", "aspect"),
    "box": ("cx", "cy", "area", "aspect", "x1", "y1", "x2", "y2", "w", "h"),
    "geo": (
        "cx",
        "cy",
        "area",
        "aspect",
        "x1",
        "y1",
        "x2",
        "y2",
        "w",
        "h",
        "bearing_g",
        "bearing_c",
        "bearing_l",
        "bearing_r",
        "bearing_b",
        "log_area",
    ),
}
NEEDS_CAMERA = {"geo"}
BASELINE_FEATURE = "bearing_g"  # in tens of degrees, like the other bearings


def box_features(
    xyxy: np.ndarray,
    width: float | np.ndarray,
    height: float | np.ndarray,
    kind: str = "paper",
    camera: Camera | None = None,
) -> np.ndarray:
    """(N, 4) pixel boxes -> (N, F) float32 features of the named set."""
    if kind not in FEATURE_SETS:
        raise ValueError(f"unknown feature set {kind!r}; known: {', '.join(FEATURE_SETS)}")
    b = np.asarray(xyxy, dtype=np.float64).reshape(-1, 4)
    W = np.broadcast_to(np.asarray(width, dtype=np.float64), b[:, 0].shape)
    H = np.broadcast_to(np.asarray(height, dtype=np.float64), b[:, 0].shape)
    x1, y1, x2, y2 = b.T
    w = np.maximum(x2 - x1, 1e-6)
    h = y2 - y1
    cols: dict[str, np.ndarray] = {
        "cx": (x1 + x2) / (2 * W),
        "cy": (y1 + y2) / (2 * H),
        "area": w * h / (W * H),
        "aspect": h / w,
        "x1": x1 / W,
        "y1": y1 / H,
        "x2": x2 / W,
        "y2": y2 / H,
        "w": w / W,
        "h": h / H,
    }
    if kind in NEEDS_CAMERA:
        if camera is None:
            raise ValueError(f"feature set {kind!r} needs the camera's intrinsics")
        uc, vc = (x1 + x2) / 2, (y1 + y2) / 2
        # Bearings in tens of degrees keep them on the same scale as the other features.
        cols["bearing_g"] = camera.ground_bearing_deg(uc, vc) / 10  # the geometric baseline itself
        cols["bearing_c"] = camera.bearing_deg(uc, vc) / 10
        cols["bearing_l"] = camera.bearing_deg(x1, vc) / 10
        cols["bearing_r"] = camera.bearing_deg(x2, vc) / 10
        cols["bearing_b"] = camera.bearing_deg(uc, y2) / 10
        cols["log_area"] = np.log(np.maximum(cols["area"], 1e-8))
    return np.stack([cols[name] for name in FEATURE_SETS[kind]], axis=1).astype(np.float32)


@dataclass
class Normaliser:
    """Affine maps for inputs (x - mean) / std and the target (y - y_mean) / y_std; identity when off."""

    mean: np.ndarray
    std: np.ndarray
    y_mean: float = 0.0
    y_std: float = 1.0

    @classmethod
    def identity(cls, n_features: int) -> Normaliser:
        return cls(np.zeros(n_features, np.float32), np.ones(n_features, np.float32))

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray) -> Normaliser:
        std = x.std(axis=0)
        return cls(
            x.mean(axis=0).astype(np.float32),
            np.where(std > 1e-8, std, 1.0).astype(np.float32),
            float(y.mean()),
            float(max(y.std(), 1e-8)),
        )

    def x(self, x: np.ndarray) -> np.ndarray:
        return np.asarray((x - self.mean) / self.std, dtype=np.float32)

    def y(self, y: np.ndarray) -> np.ndarray:
        return np.asarray((y - self.y_mean) / self.y_std, dtype=np.float32)

    def y_inverse(self, y: np.ndarray) -> np.ndarray:
        return np.asarray(y * self.y_std + self.y_mean)

    def to_dict(self) -> dict[str, object]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist(), "y_mean": self.y_mean, "y_std": self.y_std}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normaliser:
        return cls(
            np.asarray(d["mean"], np.float32), np.asarray(d["std"], np.float32), float(d["y_mean"]), float(d["y_std"])
        )
