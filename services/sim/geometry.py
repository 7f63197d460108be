"""Camera geometry shared by the renderer, the labels and the tests.

Pixel convention: pixel (col i, row j) covers [i, i+1) x [j, j+1); the principal point is the image centre
(w/2, h/2). Boxes are (x1, y1, x2, y2) with x2/y2 exclusive, so x2 - x1 is the width in pixels.
The camera looks along its forward axis, pitched down by `pitch` from the UAV's horizontal forward axis; the UAV
itself stays level (a multirotor's roll and pitch are not modelled), so only its yaw turns the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from schemas.messages import Intrinsics
from services.sim.config import CameraConfig


def wrap_deg(angle: float) -> float:
    """Wrap to (-180, 180]."""
    a = math.fmod(angle, 360.0)
    if a <= -180.0:
        a += 360.0
    elif a > 180.0:
        a -= 360.0
    return a


def bearing_deg(from_xy: tuple[float, float], to_xy: tuple[float, float]) -> float:
    """The paper's label: atan2(y_to - y_from, x_to - x_from) in degrees, lab frame."""
    return math.degrees(math.atan2(to_xy[1] - from_xy[1], to_xy[0] - from_xy[0]))


def relative_heading_deg(uav_xy: tuple[float, float], uav_yaw_rad: float, ugv_xy: tuple[float, float]) -> float:
    """Bearing of the UGV in the UAV's body frame (REP-103: positive = to the left), wrapped to (-180, 180]."""
    return wrap_deg(bearing_deg(uav_xy, ugv_xy) - math.degrees(uav_yaw_rad))


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def quaternion_yaw(q: tuple[float, float, float, float]) -> float:
    x, y, z, w = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@dataclass(frozen=True)
class CameraPose:
    eye: NDArray[np.float64]
    forward: NDArray[np.float64]
    up: NDArray[np.float64]

    @property
    def right(self) -> NDArray[np.float64]:
        return np.cross(self.forward, self.up)


def camera_pose(
    uav_xyz: tuple[float, float, float], uav_yaw: float, cam: CameraConfig, pitch_deg: float | None = None
) -> CameraPose:
    pitch = math.radians(cam.pitch_deg if pitch_deg is None else pitch_deg)
    c, s = math.cos(uav_yaw), math.sin(uav_yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    eye = np.asarray(uav_xyz, dtype=np.float64) + rot @ np.asarray(cam.mount_xyz, dtype=np.float64)
    forward = rot @ np.array([math.cos(pitch), 0.0, -math.sin(pitch)])
    up = rot @ np.array([math.sin(pitch), 0.0, math.cos(pitch)])
    return CameraPose(eye, forward, up)


def focal_px(cam: CameraConfig) -> float:
    return (cam.height / 2.0) / math.tan(math.radians(cam.fov_deg) / 2.0)


def intrinsics(cam: CameraConfig, pitch_deg: float | None = None, height_m: float = 0.0) -> Intrinsics:
    f = focal_px(cam)
    return Intrinsics(
        fx=f,
        fy=f,
        cx=cam.width / 2.0,
        cy=cam.height / 2.0,
        pitch_deg=cam.pitch_deg if pitch_deg is None else pitch_deg,
        height_m=height_m,
    )


def project(points: NDArray[np.float64], pose: CameraPose, cam: CameraConfig) -> NDArray[np.float64]:
    """World points (N, 3) to pixels (N, 2); points behind the camera get NaN."""
    rel = np.asarray(points, dtype=np.float64) - pose.eye
    z = rel @ pose.forward
    x = rel @ pose.right
    y = -(rel @ pose.up)
    f = focal_px(cam)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = cam.width / 2.0 + f * x / z
        v = cam.height / 2.0 + f * y / z
    out = np.stack([u, v], axis=1)
    out[z <= 1e-6] = np.nan
    return out


def gl_matrices(pose: CameraPose, cam: CameraConfig) -> tuple[list[float], list[float]]:
    """Column-major view and projection matrices as pybullet's computeViewMatrix/computeProjectionMatrixFOV
    build them, written out here so the world and `project` share one definition of the camera."""
    f, u, r = pose.forward, pose.up, pose.right
    e = pose.eye
    view = [
        r[0],
        u[0],
        -f[0],
        0.0,
        r[1],
        u[1],
        -f[1],
        0.0,
        r[2],
        u[2],
        -f[2],
        0.0,
        -float(r @ e),
        -float(u @ e),
        float(f @ e),
        1.0,
    ]
    n, fa = cam.near_m, cam.far_m
    t = 1.0 / math.tan(math.radians(cam.fov_deg) / 2.0)
    aspect = cam.width / cam.height
    proj = [
        t / aspect,
        0.0,
        0.0,
        0.0,
        0.0,
        t,
        0.0,
        0.0,
        0.0,
        0.0,
        (fa + n) / (n - fa),
        -1.0,
        0.0,
        0.0,
        2.0 * fa * n / (n - fa),
        0.0,
    ]
    return [float(v) for v in view], proj


def ground_distance_range(height_m: float, pitch_deg: float, fov_deg: float, far_m: float) -> tuple[float, float]:
    """Nearest and farthest ground distance in view along the optical axis' vertical plane."""
    low = math.radians(pitch_deg + fov_deg / 2.0)  # the bottom edge's depression angle
    high = math.radians(pitch_deg - fov_deg / 2.0)
    near = height_m / math.tan(low) if low < math.pi / 2 else 0.0
    far = height_m / math.tan(high) if high > 1e-3 else far_m
    return near, min(far, far_m)
