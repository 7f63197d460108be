"""Landing task: C2 (downward) frames labelled `pad_visible`, the pad centre offset and its apparent size.

Each frame is drawn to be one of: the pad of a UGV fully in view (at varied offsets, heights and yaw), partly in
view but mostly visible, a pad together with a decoy plate on the floor, and the negatives: a thin slice of a pad
at the image edge, empty floor, decoy patterns (same colours, other layouts), a decoy with a slice of a pad; and,
when asked for, `close`: the pad near the centre from 0.27–0.65 m, filling or overflowing the view.
Labels come from projecting the pad's corners with the world's own camera model: `visible_frac` is the share of the
pad's area inside the image; `pad_visible` is frac >= `visible_min`; frames with a frac between `slice_max` and
`visible_min` are re-drawn (a dead band rather than a knife edge). Offsets are the pad centre from the image centre
in [-1, 1] (x right, y down, the LandingStatus convention); `size` is the pad's side in pixels over the image width
(sqrt of its projected area, so it does not change with the pad's yaw). Lighting is wider than the world default.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import msgspec
import numpy as np

from services.sim.bodies import HUSKY_TOP_M, PAD_SIZE_M
from services.sim.config import Plate, Scene, WorldConfig
from services.sim.geometry import camera_pose, project

COLUMNS = ("pad_visible", "offset_x", "offset_y", "size", "visible_frac", "kind", "height_m")
KINDS = ("full", "full", "full", "full", "partial", "pad_decoy", "slice", "empty", "decoy", "decoy_slice")
EXTRA_KINDS = ("close",)  # drawn only when asked for (--kinds): not in the default cycle
# Camera heights above the pad for `close` frames: the pad's side spans 0.55–1.3 of C2's width, so it fills the
# view and often overflows it. The last metre of a descent looks like this, and PadNet first trained on few such
# frames: in closed-loop trials it lost the pad at 0.8 of the view while the label still said visible.
CLOSE_HEIGHT_M = (0.27, 0.65)
DECOYS = ("decoy_checker", "decoy_ring", "decoy_cross")
PAD_Z = HUSKY_TOP_M + 0.005


def check_kinds(kinds: tuple[str, ...]) -> tuple[str, ...]:
    """A frame-kind cycle, validated: non-empty, every kind one this task draws."""
    unknown = set(kinds) - set(KINDS) - set(EXTRA_KINDS)
    if not kinds or unknown:
        known = sorted(set(KINDS) | set(EXTRA_KINDS))
        raise ValueError(f"landing kinds must be a non-empty list of {known}; got {sorted(unknown)}")
    return tuple(kinds)


class LandingTask:
    name = "landing"
    camera = "c2"
    columns = COLUMNS

    def __init__(
        self,
        height_m: tuple[float, float] = (0.3, 3.0),
        visible_min: float = 0.6,
        slice_max: float = 0.25,
        light_gain: tuple[float, float] = (0.55, 1.4),
        max_tries: int = 200,
        kinds: tuple[str, ...] = KINDS,
    ) -> None:
        self.kinds = check_kinds(kinds)
        self.height_m = height_m
        self.visible_min = visible_min
        self.slice_max = slice_max
        self.light_gain = light_gain
        self.max_tries = max_tries

    def world_config(self, base: WorldConfig) -> WorldConfig:
        # Lighting at least as wide as `light_gain` (and whatever wider range the generator was given).
        gain = (min(base.light_gain[0], self.light_gain[0]), max(base.light_gain[1], self.light_gain[1]))
        return msgspec.structs.replace(base, light_gain=gain, light_gradient=max(base.light_gradient, 0.4))

    # --- geometry
    @staticmethod
    def pad_polygon(
        cfg: WorldConfig, uav: tuple[float, float, float, float], pad: tuple[float, float, float]
    ) -> np.ndarray:
        """Pixels (4, 2) of the corners of a pad at (x, y, yaw) seen by C2 from the UAV pose (x, y, z, yaw)."""
        x, y, yaw = pad
        h = PAD_SIZE_M / 2
        c, s = math.cos(yaw), math.sin(yaw)
        pts = np.array(
            [[x + c * dx - s * dy, y + s * dx + c * dy, PAD_Z] for dx, dy in ((-h, -h), (h, -h), (h, h), (-h, h))]
        )
        pose = camera_pose(uav[:3], uav[3], cfg.c2)
        return project(pts, pose, cfg.c2)

    def measure(
        self, cfg: WorldConfig, uav: tuple[float, float, float, float], pads: list[tuple[float, float, float]]
    ) -> dict[str, Any]:
        """The label for pads at (x, y, yaw): the most visible one (ties: nearest the image centre)."""
        w, h = cfg.c2.width, cfg.c2.height
        frame = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
        best: tuple[float, float, np.ndarray] | None = None
        for pad in pads:
            poly = self.pad_polygon(cfg, uav, pad).astype(np.float32)
            if np.isnan(poly).any():
                continue
            area = abs(cv2.contourArea(poly))
            if area <= 0:
                continue
            inter, _ = cv2.intersectConvexConvex(poly, frame)
            frac = min(1.0, float(inter) / area)
            ctr = poly.mean(axis=0)
            d = float(np.hypot(ctr[0] - w / 2, ctr[1] - h / 2))
            if best is None or (frac, -d) > (best[0], -best[1]):
                best = (frac, d, poly)
        if best is None or best[0] <= 0:
            return {"pad_visible": 0, "offset_x": 0.0, "offset_y": 0.0, "size": 0.0, "visible_frac": 0.0}
        frac, _, poly = best
        ctr = poly.mean(axis=0)
        visible = frac >= self.visible_min
        side = math.sqrt(abs(cv2.contourArea(poly)))
        return {
            "pad_visible": int(visible),
            "offset_x": round(float(np.clip((ctr[0] - w / 2) / (w / 2), -1, 1)), 4) if visible else 0.0,
            "offset_y": round(float(np.clip((ctr[1] - h / 2) / (h / 2), -1, 1)), 4) if visible else 0.0,
            "size": round(min(1.0, side / w), 4) if visible else 0.0,
            "visible_frac": round(frac, 4),
        }

    def measure_world(self, world: Any) -> dict[str, Any]:
        """The same label from the live world's ground truth (what a test checks the scene-side label against)."""
        s = world.uav
        pads = [(t.x, t.y, math.radians(t.yaw_deg)) for t in world.truth()]
        return self.measure(world.config, (s.x, s.y, s.z, s.yaw), pads)

    def _fits(self, kind: str, frac: float) -> bool:
        if kind in ("full", "pad_decoy"):
            return frac >= 0.999
        if kind == "partial":
            return self.visible_min <= frac < 0.98
        if kind == "close":
            return frac >= self.visible_min
        if kind in ("slice", "decoy_slice"):
            return 0.0 < frac <= self.slice_max
        return frac == 0.0

    # --- scenes
    def _height(self, rng: np.random.Generator, span: tuple[float, float] | None = None) -> float:
        # Log-uniform: as many frames between 0.3 and 0.9 m as between 0.9 and 2.7 m. The last half metre of a
        # descent is where the controller decides on touchdown from the pad's apparent size, so it must be covered.
        lo, hi = span or self.height_m
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))

    def _draw(self, world: Any, rng: np.random.Generator, kind: str, seed: int) -> tuple[Scene, float]:
        scene: Scene = world.sample_scene(rng, seed)
        height = self._height(rng, CLOSE_HEIGHT_M if kind == "close" else self.height_m)
        ugv = scene.ugvs[0]
        yaw = float(rng.uniform(-math.pi, math.pi))
        # Ground footprint half-width of C2 at this height: how far off the pad the UAV may sit.
        reach = (height + 0.12) * math.tan(math.radians(world.config.c2.fov_deg / 2))
        plates: list[Plate] = []
        if kind in ("empty", "decoy"):
            far = max(3.0, 2.5 * reach + 1.0)
            ang = float(rng.uniform(-math.pi, math.pi))
            x, y = ugv.x + far * math.cos(ang), ugv.y + far * math.sin(ang)
            z = self._height(rng) + 0.12 + PAD_Z
        else:
            lim = {"full": 0.8, "pad_decoy": 0.6, "partial": 1.15, "slice": 1.45, "decoy_slice": 1.45, "close": 0.45}
            lim_m = lim[kind] * reach
            r = (
                lim_m * math.sqrt(float(rng.random()))
                if kind in ("full", "pad_decoy", "close")
                else lim_m * float(rng.uniform(0.75, 1.0))
            )
            ang = float(rng.uniform(-math.pi, math.pi))
            x, y = ugv.x + r * math.cos(ang), ugv.y + r * math.sin(ang)
            z = PAD_Z + 0.12 + height
        if kind in ("decoy", "pad_decoy", "decoy_slice"):
            floor_reach = z * math.tan(math.radians(world.config.c2.fov_deg / 2))
            for _ in range(int(rng.integers(1, 3))):
                a, d = float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(0.0, 0.7)) * floor_reach
                plates.append(
                    Plate(
                        x=x + d * math.cos(a),
                        y=y + d * math.sin(a),
                        yaw=float(rng.uniform(-3.2, 3.2)),
                        size_m=float(rng.uniform(0.4, 0.8)),
                        pattern=DECOYS[int(rng.integers(3))],
                    )
                )
        scene = msgspec.structs.replace(scene, uav=(x, y, z, yaw), plates=tuple(plates))
        return scene, z - 0.12 - PAD_Z

    def sample(self, world: Any, rng: np.random.Generator, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        """One frame: (C2 image (H, W) uint8, label row). The kind cycles with the index through `kinds` (by
        default 60% show a pad; a hard-negative set for training repeats the decoy kinds)."""
        kind = self.kinds[index % len(self.kinds)]
        for _ in range(self.max_tries):
            scene, height = self._draw(world, rng, kind, seed=int(rng.integers(2**31)))
            lab = self.measure(world.config, scene.uav, [(t.x, t.y, t.yaw) for t in scene.ugvs])
            if self._fits(kind, lab["visible_frac"]):
                world.reset(scene=scene)
                break
        else:
            raise RuntimeError(f"landing task: no {kind} scene after {self.max_tries} tries (frame {index})")
        image, _ = world.render("c2", boxes=False)
        return image, {**lab, "kind": kind, "height_m": round(height, 3)}
