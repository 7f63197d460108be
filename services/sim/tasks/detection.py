"""Detection / heading task: C1 frames of UGVs driving, YOLO labels, and one frames.csv row per visible UGV.

Frames come in driving episodes, as a real lab records video: frame i is step (i mod E) of episode (i div E), whose
scene is sampled from (dataset seed, episode). A worker that starts mid-episode fast-forwards the kinematics (cheap),
and the image noise is reseeded per frame, so a frame's labels and pixels depend only on (seed, index) (World._warm_up
and tests/test_sim_dataset.py say why that needs care with the EGL renderer). A whole episode goes to
one split, so train and test never share near-identical neighbouring frames.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.sim.config import WorldConfig
from services.sim.geometry import intrinsics
from services.sim.tasks import Sample

COLUMNS = (
    "ugv", "x1", "y1", "x2", "y2", "cx", "cy", "area", "aspect",
    "uav_x", "uav_y", "uav_yaw_deg", "ugv_x", "ugv_y", "theta_deg", "rel_heading_deg", "occluded",
    "cut_off", "visible_frac", "pixels", "distance_m", "ugv_yaw_deg", "uav_z", "pitch_deg", "episode", "timestamp_s",
)  # fmt: skip


def _seed(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


EPISODE_FRAMES = 20  # default frames per driving episode
FPS = 5.0  # default frame rate within an episode


class DetectionTask:
    name = "detection"
    camera = "c1"
    columns = COLUMNS

    def __init__(self, episode_frames: int = EPISODE_FRAMES, fps: float = FPS, min_pixels: int = 20) -> None:
        self.episode_frames = episode_frames
        self.fps = fps
        self.min_pixels = min_pixels  # fewer visible pixels: neither a label nor a row (a speck, not a UGV)
        self._seed = 0
        self._at: tuple[int, int] = (-1, -1)  # (episode, step) the world is at

    def setup(self, seed: int, frames: int) -> None:
        self._seed = seed
        # Small sets still get ~10 episodes, so all three splits exist.
        self.episode_frames = max(1, min(self.episode_frames, frames // 10))
        self._at = (-1, -1)

    def world_config(self, base: WorldConfig) -> WorldConfig:
        # The columns follow the config: the generator calls this before it writes the frames.csv header.
        if base.amodal_boxes:
            self.columns = COLUMNS + ("vx1", "vy1", "vx2", "vy2")
        return base

    def group(self, index: int) -> int:
        return index // self.episode_frames

    def _seek(self, world: Any, episode: int, step: int) -> None:
        if self._at[0] != episode or self._at[1] > step:
            world.reset(seed=_seed(self._seed, episode))
            self._at = (episode, 0)
        while self._at[1] < step:
            world.step(1.0 / self.fps)
            self._at = (episode, self._at[1] + 1)

    def sample(self, world: Any, rng: np.random.Generator, index: int) -> Sample:
        episode, step = divmod(index, self.episode_frames)
        self._seek(world, episode, step)
        world.reseed_noise(_seed(self._seed, index, 3))
        image, boxes = world.render("c1")
        h, w = image.shape
        truth = {t.name: t for t in world.truth()}
        s = world.uav
        rows: list[dict[str, Any]] = []
        yolo: list[tuple[int, float, float, float, float]] = []
        for b in boxes:
            if b.kind != "ugv" or b.pixels < self.min_pixels:
                continue
            t = truth[b.name]
            # amodal sets label the whole UGV (x1..y2) and keep the visible box beside it (vx1..vy2)
            x1, y1, x2, y2 = b.amodal if b.amodal is not None else b.xyxy
            bw, bh = x2 - x1, y2 - y1
            cx, cy = (x1 + x2) / (2 * w), (y1 + y2) / (2 * h)
            yolo.append((0, cx, cy, bw / w, bh / h))
            visible = {"vx1": b.x1, "vy1": b.y1, "vx2": b.x2, "vy2": b.y2} if b.amodal is not None else {}
            rows.append({
                "ugv": b.name, "x1": x1, "y1": y1, "x2": x2, "y2": y2, **visible,
                "cx": round(cx, 6), "cy": round(cy, 6), "area": round(bw * bh / (w * h), 8),
                "aspect": round(bh / bw, 6),
                "uav_x": round(s.x, 5), "uav_y": round(s.y, 5), "uav_yaw_deg": round(world.uav_yaw_deg(), 5),
                "ugv_x": round(t.x, 5), "ugv_y": round(t.y, 5), "theta_deg": round(t.theta_deg, 6),
                "rel_heading_deg": round(t.rel_heading_deg, 6), "occluded": int(b.flagged),
                "cut_off": int(b.cut_off), "visible_frac": round(b.visible_frac, 4), "pixels": b.pixels,
                "distance_m": round(t.distance_m, 4), "ugv_yaw_deg": round(t.yaw_deg, 4), "uav_z": round(s.z, 4),
                "pitch_deg": round(world.camera_pitch("c1"), 4), "episode": episode,
                "timestamp_s": round(index / self.fps, 4),
            })  # fmt: skip
        return Sample(image=image, rows=rows, yolo=yolo)

    def dataset_yaml(self, out_dir: str, cfg: WorldConfig) -> str:
        c1 = cfg.c1
        k = intrinsics(c1)
        camera = (
            f"camera:\n  width: {c1.width}\n  height: {c1.height}\n  fov_deg: {c1.fov_deg}\n"
            f"  fx: {k.fx:.6f}\n  fy: {k.fy:.6f}\n  cx: {k.cx}\n  cy: {k.cy}\n  mount_x_m: {c1.mount_xyz[0]}\n"
        )
        if cfg.uav_pose == "fixed":  # per-frame values are in frames.csv (uav_z, pitch_deg) when the pose varies
            camera += f"  pitch_deg: {c1.pitch_deg}\n  height_m: {cfg.uav_start[2]}\n"
        return (
            f"# YOLO dataset written by uavugv dataset generate (task detection)\npath: {out_dir}\n"
            "train: images/train\nval: images/val\ntest: images/test\nnc: 1\nnames: ['ugv']\n" + camera
        )
