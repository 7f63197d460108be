"""The simulated lab: a pybullet world (DIRECT mode) with Husky UGVs, obstacles, pads, a kinematic UAV and two
cameras, plus the mocap ground truth a VICON room would give.

Every body is kinematic: the world sets poses each step instead of integrating contact dynamics, so a scene replays
exactly from its seed and a step costs microseconds; pybullet is used for what it is good at (URDF meshes,
rendering, exact segmentation masks, closest-point queries). Bodies are loaded once into a pool and parked below the
floor when a scene does not use them, because loading a Husky costs far more than moving one.
"""

from __future__ import annotations

import logging
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
import pybullet as pb
import pybullet_data
from numpy.typing import NDArray

from schemas.messages import BodyPose, Intrinsics
from services.sim import bodies as B
from services.sim.config import CameraConfig, Plate, Scene, WorldConfig
from services.sim.geometry import (
    camera_pose,
    gl_matrices,
    intrinsics,
    wrap_deg,
    yaw_quaternion,
)
from services.sim.labels import VisibleBox, extract_boxes
from services.sim.scene import N_FLOORS, sample_scene
from services.sim.textures import (
    FLOOR_KINDS,
    apply_lighting,
    floor_texture,
    lighting_field,
    pattern_texture,
    write_png,
)
from services.sim.trajectory import UnicycleState
from services.sim.truth import Contact, UgvTruth, contacts, mocap_poses, ugv_truth

log = logging.getLogger(__name__)
Camera = Literal["c1", "c2"]


@dataclass
class UavState:
    x: float
    y: float
    z: float
    yaw: float
    v_body: NDArray[np.float64]  # vx, vy, vz (m/s, body frame), yaw rate (rad/s)
    cmd: NDArray[np.float64]


class World:
    """Use as a context manager, or call `close()`. Not thread-safe; one World per process is the norm."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = config or WorldConfig()
        with B.quiet_stdout():
            self.client = pb.connect(pb.DIRECT)
            self.renderer = B.load_renderer(self.client, self.config.renderer)
        self._tmp = tempfile.TemporaryDirectory(prefix="uavugv-sim-")
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        self._build_pool()
        self.time_s = 0.0
        self.frame_index = 0
        self.reset(self.config.seed)
        self._warm_up()

    def _warm_up(self) -> None:
        """Two throwaway 8-pixel renders. With the EGL plugin a World's first two renders come out differently from
        every later one (133 of 4,096 pixels on a UGV's edge, the same scene), whatever the size or the scene; from
        the third on, a frame's pixels no longer depend on what was rendered before, so a dataset frame is the same
        whichever worker draws it and in whatever order (measured; tests/test_sim_dataset.py holds it)."""
        for _ in range(2):
            self._raw("c1", scale=8 / max(self.config.c1.width, self.config.c1.height))

    # --- lifecycle
    def close(self) -> None:
        if self.client >= 0:
            with B.quiet_stdout():
                pb.disconnect(physicsClientId=self.client)
            self.client = -1
            self._tmp.cleanup()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _build_pool(self) -> None:
        c, cfg, tmp = self.client, self.config, Path(self._tmp.name)
        rng = np.random.default_rng([cfg.seed, 7])
        # Floors first, so every floor uid is below every other body's (the mask test is one comparison).
        self._floors = []
        for i in range(N_FLOORS if cfg.floor_textures else 1):
            img = floor_texture(FLOOR_KINDS[i % len(FLOOR_KINDS)] if cfg.floor_textures else "plain", rng)
            png = write_png(img, tmp / f"floor{i}.png")
            tile_m = float(rng.uniform(1.5, 4.0))
            obj = B.write_quad_obj(tmp, f"floor{i}", png, 0.5, 2 * B.FLOOR_HALF_M / tile_m)
            self._floors.append(B.make_quad(c, obj, 2 * B.FLOOR_HALF_M, i, collide=False))
        self._floor_max = max(self._floors)
        self._plane = B.make_floor_collider(c)
        self._pattern_obj = {}
        for name in B.PATTERNS:
            png = write_png(pattern_texture(name), tmp / f"{name}.png")
            self._pattern_obj[name] = B.write_quad_obj(tmp, name, png, 0.5, 1.0)
        self._plates: list[int] = []
        self._obstacles: list[int] = []
        self._uav = B.make_uav(c, cfg.uav_size_m)
        self.names: dict[int, str] = {self._plane: "floor", self._uav: "uav"}
        self.kinds: dict[int, str] = {self._plane: "floor", self._uav: "uav"}
        self._ugvs: list[int] = []
        self._pads: list[int] = []

    def _fit_pool(self, n: int) -> None:
        """Exactly n Huskies (and pads) loaded: a parked Husky costs as much render time as a visible one (its
        meshes are still drawn), while loading one costs about as much as one render."""
        if n > self.config.max_ugvs:
            raise ValueError(f"a scene with {n} UGVs exceeds max_ugvs={self.config.max_ugvs}")
        while len(self._ugvs) > n:
            for uid in (self._ugvs.pop(), self._pads.pop()):
                pb.removeBody(uid, physicsClientId=self.client)
                self.names.pop(uid, None)
                self.kinds.pop(uid, None)
        while len(self._ugvs) < n:
            i = len(self._ugvs)
            u = B.load_husky(self.client, i)
            p = B.make_quad(self.client, self._pattern_obj["pad"], B.PAD_SIZE_M, i)
            self._ugvs.append(u)
            self._pads.append(p)
            self.names[u], self.kinds[u] = f"ugv{i}", "ugv"
            self.names[p], self.kinds[p] = f"pad{i}", "pad"

    # --- scenes
    def sample_scene(self, rng: np.random.Generator, seed: int = 0) -> Scene:
        return sample_scene(self.config, rng, seed)

    def reset(self, seed: int | None = None, scene: Scene | None = None) -> Scene:
        """Start a new scene: the one given, or one sampled from the config with `seed`."""
        if scene is None:
            seed = self.config.seed if seed is None else seed
            scene = self.sample_scene(np.random.default_rng([seed, 1]), seed)
        c = self.client
        self.scene = scene
        self._rng = np.random.default_rng([scene.seed, 2])  # image noise and mocap noise
        self.time_s, self.frame_index = 0.0, 0
        x, y, z, yaw = scene.uav
        self.uav = UavState(x, y, z, yaw, np.zeros(4), np.zeros(4))
        self._fit_pool(len(scene.ugvs))
        self._tracks = [UnicycleState(t) for t in scene.ugvs]
        for uid in self._obstacles + self._plates:
            pb.removeBody(uid, physicsClientId=c)
            self.names.pop(uid, None)
            self.kinds.pop(uid, None)
        self._obstacles = [B.make_obstacle(c, o) for o in scene.obstacles]
        for i, uid in enumerate(self._obstacles):
            self.names[uid], self.kinds[uid] = f"obstacle{i}", "obstacle"
        self._plates = [self._make_plate(pl) for pl in scene.plates]
        for i, uid in enumerate(self._plates):
            self.names[uid], self.kinds[uid] = f"plate{i}", "plate"
        active = scene.floor % len(self._floors) if scene.floor >= 0 else 0
        for i, uid in enumerate(self._floors):
            pb.resetBasePositionAndOrientation(
                uid, [0, 0, 0 if i == active else B.PARK_Z - 5], [0, 0, 0, 1], physicsClientId=c
            )
        g = scene.floor_grey
        pb.changeVisualShape(self._floors[active], -1, rgbaColor=[g, g, g, 1], physicsClientId=c)
        self._field: dict[Camera, NDArray[np.float32]] = {}
        self._sync()
        return scene

    def reseed_noise(self, seed: int) -> None:
        """Restart the image/mocap noise stream: a dataset frame then never depends on the renders before it."""
        self._rng = np.random.default_rng([seed, 2])

    def _make_plate(self, pl: Plate) -> int:
        uid = B.make_quad(self.client, self._pattern_obj[pl.pattern], pl.size_m, 0)
        pb.resetBasePositionAndOrientation(
            uid, [pl.x, pl.y, 0.001], yaw_quaternion(pl.yaw), physicsClientId=self.client
        )
        return uid

    def _sync(self) -> None:
        """Push the kinematic state into pybullet; unused pool bodies are parked below the floor."""
        c = self.client
        for i, (u, p) in enumerate(zip(self._ugvs, self._pads, strict=True)):
            if i < len(self._tracks):
                t = self._tracks[i]
                q = yaw_quaternion(t.yaw)
                pb.resetBasePositionAndOrientation(u, [t.x, t.y, 0.0], q, physicsClientId=c)
                visible = self.config.pads
                pad_z = B.HUSKY_TOP_M + 0.003 if visible else B.PARK_Z
                pb.resetBasePositionAndOrientation(p, [t.x, t.y, pad_z], q, physicsClientId=c)
            else:
                pb.resetBasePositionAndOrientation(u, [3.0 * i, 0.0, B.PARK_Z], [0, 0, 0, 1], physicsClientId=c)
                pb.resetBasePositionAndOrientation(p, [3.0 * i, 3.0, B.PARK_Z], [0, 0, 0, 1], physicsClientId=c)
        s = self.uav
        pb.resetBasePositionAndOrientation(self._uav, [s.x, s.y, s.z], yaw_quaternion(s.yaw), physicsClientId=c)

    # --- dynamics
    def apply_command(self, vx: float, vy: float, vz: float, yaw_rate: float) -> None:
        """Body-frame (REP-103) velocity command, clipped to the limits; reached through a first-order lag."""
        cfg = self.config
        v = np.array([vx, vy], dtype=np.float64)
        n = float(np.linalg.norm(v))
        if n > cfg.uav_max_speed_mps:
            v *= cfg.uav_max_speed_mps / n
        vz = float(np.clip(vz, -cfg.uav_max_vz_mps, cfg.uav_max_vz_mps))
        wz = float(np.clip(yaw_rate, -cfg.uav_max_yaw_rate_radps, cfg.uav_max_yaw_rate_radps))
        self.uav.cmd = np.array([v[0], v[1], vz, wz])

    def step(self, dt: float | None = None) -> None:
        cfg = self.config
        dt = cfg.physics_dt if dt is None else dt
        n = max(1, round(dt / cfg.physics_dt))
        h = dt / n
        alpha = 1.0 - math.exp(-h / cfg.uav_tau_s)
        s = self.uav
        floor_z = cfg.uav_size_m[2] / 2.0
        for _ in range(n):
            s.v_body += alpha * (s.cmd - s.v_body)
            vx, vy, vz, wz = (float(v) for v in s.v_body)
            c, sn = math.cos(s.yaw), math.sin(s.yaw)
            s.x += (c * vx - sn * vy) * h
            s.y += (sn * vx + c * vy) * h
            s.z = max(floor_z, s.z + vz * h)
            s.yaw = math.atan2(math.sin(s.yaw + wz * h), math.cos(s.yaw + wz * h))
            for t in self._tracks:
                t.advance(self.time_s, h)
            self.time_s += h
        self._sync()

    def set_uav_pose(self, x: float, y: float, z: float, yaw: float) -> None:
        self.uav.x, self.uav.y, self.uav.z, self.uav.yaw = x, y, z, yaw
        self._sync()

    # --- sensing
    def camera_config(self, camera: Camera) -> CameraConfig:
        return self.config.c1 if camera == "c1" else self.config.c2

    def camera_pitch(self, camera: Camera) -> float:
        return self.scene.c1_pitch_deg if camera == "c1" else self.config.c2.pitch_deg

    def intrinsics(self, camera: Camera = "c1") -> Intrinsics:
        return intrinsics(self.camera_config(camera), float(self.camera_pitch(camera)), float(self.uav.z))

    def camera_pose(self, camera: Camera = "c1") -> Any:
        s = self.uav
        return camera_pose((s.x, s.y, s.z), s.yaw, self.camera_config(camera), self.camera_pitch(camera))

    def _raw(self, camera: Camera, scale: float = 1.0, seg: bool = True) -> tuple[Any, Any]:
        cam = self.camera_config(camera)
        w, h = max(8, round(cam.width * scale)), max(8, round(cam.height * scale))
        view, proj = gl_matrices(self.camera_pose(camera), cam)
        lt = self.scene.lighting
        renderer = pb.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else pb.ER_TINY_RENDERER
        # Without the segmentation mask the EGL render is ~18 % faster (same pixels): frames that need no boxes.
        flags = 0 if seg else pb.ER_NO_SEGMENTATION_MASK
        with B.quiet_stdout():  # the EGL plugin prints a banner on some renders (a new buffer size)
            _, _, rgba, _, mask = pb.getCameraImage(
                w, h, view, proj, renderer=renderer, lightDirection=lt.light_dir, shadow=int(lt.shadows),
                flags=flags, physicsClientId=self.client,
            )  # fmt: skip
        return np.asarray(rgba, np.uint8).reshape(h, w, 4), (np.asarray(mask, np.int32).reshape(h, w) if seg else None)

    def render(self, camera: Camera = "c1", boxes: bool = True) -> tuple[NDArray[np.uint8], list[VisibleBox]]:
        """A grayscale uint8 image (H, W) and the visible box of every UGV / pad / obstacle / plate in it."""
        rgba, seg = self._raw(camera, seg=boxes)
        grey = cv2.cvtColor(rgba, cv2.COLOR_RGBA2GRAY)
        lt = self.scene.lighting
        if camera not in self._field:
            self._field[camera] = lighting_field(*grey.shape, lt.gain, lt.gradient, lt.gamma)
        image = apply_lighting(grey, self._field[camera], lt.gamma, lt.noise_sigma, self._rng)
        self.frame_index += 1
        return image, (extract_boxes(self, camera, seg) if boxes else [])

    def isolated_mask(self, camera: Camera, uids: list[int], scale: float) -> NDArray[np.bool_]:
        """Where `uids` would show with every other movable body out of the way, at `scale` of the camera's size."""
        others = [u for u in self._ugvs + self._pads + self._obstacles if u not in uids]
        saved = [pb.getBasePositionAndOrientation(u, physicsClientId=self.client) for u in others]
        for u in others:
            pb.resetBasePositionAndOrientation(u, [0, 0, B.PARK_Z], [0, 0, 0, 1], physicsClientId=self.client)
        _, seg = self._raw(camera, scale)
        for u, (pos, orn) in zip(others, saved, strict=True):
            pb.resetBasePositionAndOrientation(u, pos, orn, physicsClientId=self.client)
        return np.isin(seg, uids)

    def isolated_pixels(self, camera: Camera, uids: list[int], scale: float) -> int:
        """Pixels `uids` would cover with every other movable body out of the way (for the occlusion share)."""
        return int(self.isolated_mask(camera, uids, scale).sum() / (scale * scale))

    # --- ground truth
    def active_ugvs(self) -> list[tuple[int, int]]:
        """(UGV uid, pad uid) of the UGVs in the current scene."""
        return list(zip(self._ugvs, self._pads, strict=True))[: len(self._tracks)]

    def movable(self) -> list[int]:
        return [u for pair in self.active_ugvs() for u in pair] + self._obstacles + self._plates

    def bodies(self) -> dict[str, str]:
        """name -> kind for every body in the scene."""
        return {self.names[u]: self.kinds[u] for u in [self._uav, *self.movable()]}

    def poses(self, noise: bool = True) -> list[BodyPose]:
        """The mocap sample: 6-DoF pose of the UAV, every UGV and every obstacle (lab frame, z up)."""
        return mocap_poses(self, noise)

    def truth(self) -> list[UgvTruth]:
        """Per-UGV labels (theta, relative heading, distance) from the exact poses."""
        return ugv_truth(self)

    def uav_yaw_deg(self) -> float:
        return wrap_deg(math.degrees(self.uav.yaw))

    def collisions(self, margin_m: float = 0.0) -> list[Contact]:
        """Everything within `margin_m` of the UAV's collision box (the floor included)."""
        return contacts(self, margin_m)
