"""The geometric baseline: a calibrated pinhole camera turns a box into a bearing, no learning involved.

The ray through a pixel leaves the camera, which sits straight above the UAV's origin, so its horizontal
bearing is the bearing of every point on it: no height or ground plane is needed, only the intrinsics and the
mount pitch. What the baseline cannot know is where in the box the UGV's reference point projects (the box hides
the UGV's orientation, and perspective shifts the box centre), which is what the learned model can absorb.

Frames: body REP-103 (x forward, y left, z up); camera x right, y down, z forward; pitch positive = looking down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_HFOV_DEG = 60.0
DEFAULT_PITCH_DEG = 20.0
DEFAULT_HEIGHT_M = 1.5
DEFAULT_MOUNT_X_M = 0.3
DEFAULT_TARGET_Z_M = 0.2


@dataclass(frozen=True)
class Camera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    pitch_deg: float = DEFAULT_PITCH_DEG
    height_m: float = DEFAULT_HEIGHT_M  # of the camera above the ground
    mount_x_m: float = DEFAULT_MOUNT_X_M  # camera ahead of the UAV centre, from which headings are measured
    target_z_m: float = DEFAULT_TARGET_Z_M  # height of the UGV point the box centre is taken to see

    @classmethod
    def from_fov(
        cls,
        width: int,
        height: int,
        fov_deg: float = DEFAULT_HFOV_DEG,
        pitch_deg: float = DEFAULT_PITCH_DEG,
        height_m: float = DEFAULT_HEIGHT_M,
        mount_x_m: float = DEFAULT_MOUNT_X_M,
    ) -> Camera:
        f = (height / 2) / math.tan(math.radians(fov_deg) / 2)  # vertical FOV (PyBullet's), square pixels
        return cls(width, height, f, f, width / 2, height / 2, pitch_deg, height_m, mount_x_m)

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p = math.radians(self.pitch_deg)
        forward = np.array([math.cos(p), 0.0, -math.sin(p)])
        right = np.array([0.0, -1.0, 0.0])
        down = np.array([-math.sin(p), 0.0, -math.cos(p)])
        return forward, right, down

    def project(self, points_body: np.ndarray) -> np.ndarray:
        """(N, 3) points in the body frame (z from the ground) -> (N, 2) pixels (u right, v down)."""
        forward, right, down = self._axes()
        d = points_body - np.array([self.mount_x_m, 0.0, self.height_m])
        z = d @ forward
        return np.stack([self.cx + self.fx * (d @ right) / z, self.cy + self.fy * (d @ down) / z], axis=1)

    def in_front(self, points_body: np.ndarray) -> np.ndarray:
        forward, _, _ = self._axes()
        return np.asarray((points_body - np.array([self.mount_x_m, 0.0, self.height_m])) @ forward > 0.05)

    def bearing_deg(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """REP-103 bearing (positive = left) of the rays through pixels (u, v)."""
        p = math.radians(self.pitch_deg)
        a = (np.asarray(u, dtype=float) - self.cx) / self.fx
        b = (np.asarray(v, dtype=float) - self.cy) / self.fy
        # ray = forward + a*right + b*down; its body x and y components:
        return np.asarray(np.degrees(np.arctan2(-a, math.cos(p) - b * math.sin(p))), dtype=float)

    def ground_bearing_deg(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """REP-103 bearing from the UAV centre of the point where the ray through (u, v) meets the plane at
        `target_z_m`; the camera's own ray bearing where the ray never meets it."""
        p = math.radians(self.pitch_deg)
        a = (np.asarray(u, dtype=float) - self.cx) / self.fx
        b = (np.asarray(v, dtype=float) - self.cy) / self.fy
        rx, ry, rz = math.cos(p) - b * math.sin(p), -a, -math.sin(p) - b * math.cos(p)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.target_z_m - self.height_m) / rz
        hit = np.isfinite(t) & (t > 0)
        t = np.where(hit, t, 1e6)  # far along the ray: its own bearing
        return np.asarray(np.degrees(np.arctan2(t * ry, t * rx + self.mount_x_m)), dtype=float)


def baseline_heading_deg(xyxy: np.ndarray, camera: Camera) -> np.ndarray:
    """Bearing, from the UAV centre, of the ground point seen at each box centre; (N, 4) px -> (N,) degrees."""
    xyxy = np.asarray(xyxy, dtype=float).reshape(-1, 4)
    return camera.ground_bearing_deg((xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2)


def _flat_yaml(path: Path) -> dict[str, str]:
    """The flat `key: value` lines of a YAML file (nested keys as `a.b`); enough for dataset metadata
    without a YAML dependency."""
    out: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip() or ":" not in line or line.strip().startswith("-"):
            continue
        indent = len(line) - len(line.lstrip())
        key, _, value = line.strip().partition(":")
        while stack and stack[-1][0] >= indent:
            stack.pop()
        full = ".".join([k for _, k in stack] + [key.strip()])
        if value.strip():
            out[full] = value.strip().strip("'\"")
        else:
            stack.append((indent, key.strip()))
    return out


def _pick(meta: dict[str, str], *names: str) -> float | None:
    for name in names:
        for key, value in meta.items():
            if key == name or key.endswith("." + name):
                try:
                    return float(value)
                except ValueError:
                    continue
    return None


def camera_for_dataset(
    data_dir: str | Path,
    width: int,
    height: int,
    fov_deg: float = DEFAULT_HFOV_DEG,
    pitch_deg: float = DEFAULT_PITCH_DEG,
    height_m: float = DEFAULT_HEIGHT_M,
    mount_x_m: float = DEFAULT_MOUNT_X_M,
) -> Camera:
    """The dataset's C1 camera from its dataset.yaml (fx/fy/cx/cy, or a field of view; pitch, height, mount),
    else the given defaults (the sim's: 60° vertical FOV, 20° pitch, 1.5 m, 0.3 m ahead)."""
    meta: dict[str, str] = {}
    for name in ("dataset.yaml", "camera.yaml"):
        if (Path(data_dir) / name).exists():
            meta.update(_flat_yaml(Path(data_dir) / name))

    def pick(default: float, *names: str) -> float:
        value = _pick(meta, *names)
        return default if value is None else value

    pitch = pick(pitch_deg, "pitch_deg", "camera_pitch_deg", "c1_pitch_deg")
    cam_h = pick(height_m, "height_m", "camera_height_m", "uav_z")
    mount = pick(mount_x_m, "mount_x_m")
    fx = _pick(meta, "fx")
    if fx is not None:
        return Camera(
            width, height, fx, pick(fx, "fy"), pick(width / 2, "cx"), pick(height / 2, "cy"), pitch, cam_h, mount
        )
    return Camera.from_fov(width, height, pick(fov_deg, "fov_deg", "vfov_deg", "fov"), pitch, cam_h, mount)
