"""Collision task: C1 frames labelled `collision` (a body inside the corridor ahead) and a `steering` target.

The corridor is the volume the UAV sweeps flying straight ahead, in its body frame: x from `near_m` to `far_m`,
|y| <= `half_width_m`, z within the UAV's height band plus margins. It is cut to what DroNet sees: its input is the
bottom-centre 200x200 crop of the frame resized to 320x240, whose half-angle across is
atan(200/320 * tan(hfov/2)) (about 19.8 degrees for the default 60 degree C1), so near the UAV the corridor narrows
to that wedge. Scenes with a body in the part of the corridor the crop cannot see (blind) are re-drawn rather than
labelled: a label the camera cannot support only teaches noise.

Labels are geometric (pybullet closest points between a collision-only corridor body and every obstacle and UGV),
so they hold for every obstacle in the scene, not only the one the task placed. Half the frames are drawn to be
positive (an obstacle or a UGV placed in the corridor) and half negative (obstacles placed just beside, beyond or
below it: the hard cases; with `open_share`, that share of them an open floor with no obstacle at all; with
`ugv_below_share`, that share a parked UGV straight ahead under a UAV flying high enough to pass it). With
`aligned_floor_share`, that share of all frames, of either class, is drawn over a floor with straight lines
(tiles, checker, planks) and the UAV facing along them, so the lines run towards the horizon like the edges of a
box. A frame is kept only when the geometric label matches what was drawn, which keeps
the classes balanced. A free frame also keeps every body `clear_m` away from the corridor: near misses are
re-drawn, so the two classes are separated by a dead band instead of meeting at a knife edge. Steering (REP-103, positive = left) points to the free side: away from the lateral centre of
the nearest blocking body, stronger the nearer it is; 0 when the corridor is free.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import msgspec
import numpy as np
import pybullet as pb

from services.sim.bodies import HUSKY_TOP_M
from services.sim.config import Obstacle, Scene, Trajectory, WorldConfig
from services.sim.geometry import focal_px
from services.sim.scene import N_FLOORS
from services.sim.textures import FLOOR_KINDS

COLUMNS = ("collision", "steering", "distance_m", "lateral_m", "uav_z", "blocker")
LINED_FLOORS = tuple(i for i in range(N_FLOORS) if FLOOR_KINDS[i % len(FLOOR_KINDS)] in ("tiles", "checker", "planks"))
ALIGNED_DEG = 12.0


@dataclass(frozen=True)
class Corridor:
    near_m: float = 0.7
    far_m: float = 2.6
    half_width_m: float = 0.4
    below_m: float = 0.35  # below the UAV's centre: its half height (0.075) plus a margin
    above_m: float = 0.2
    clear_m: float = 0.25  # a free frame keeps every body this far from the corridor (a dead band between classes)


class CollisionTask:
    name = "collision"
    camera = "c1"
    columns = COLUMNS

    def __init__(
        self,
        corridor: Corridor | None = None,
        uav_z: tuple[float, float] = (0.5, 1.7),
        max_tries: int = 40,
        c1_px: int = 320,
        open_share: float = 0.0,
        ugv_below_share: float = 0.0,
        aligned_floor_share: float = 0.0,
    ) -> None:
        self.corridor = corridor or Corridor()
        # Free frames drawn with no obstacle anywhere (an open floor, maybe a far UGV). 0 keeps the original
        # datasets' draws; DroNet trained without them raised alarms over a bare floor (closed-loop seed 130106).
        self.open_share = open_share
        # Free frames drawn as a parked UGV straight ahead with the UAV high enough to pass over it. DroNet trained
        # without them took the target UGV itself for an obstacle at 2.5 m and held the UAV in avoid until the
        # trial ran out (closed-loop seed 240155). 0 keeps the older datasets' draws.
        self.ugv_below_share = ugv_below_share
        # Frames (either class) over a lined floor with the UAV facing along its lines, within ALIGNED_DEG. DroNet
        # trained without them read p 0.8-1.0 for 20 s over planks running ahead with nothing in the corridor
        # (closed-loop seeds 410026 and 410185 of world 410000; 290195 of 290000): the converging lines look like
        # an obstacle's edges, and a random yaw lines them up in only a few frames in a hundred. Both classes, so
        # the lines are learnt as no evidence either way. 0 keeps the older datasets' draws.
        self.aligned_floor_share = aligned_floor_share
        self.c1_px = c1_px
        self.uav_z = uav_z
        self.max_tries = max_tries
        self._client = -1
        self._zones: dict[str, int] = {}

    def world_config(self, base: WorldConfig) -> WorldConfig:
        # DroNet sees a 320x240 resize, so rendering C1 at 640x640 would cost 3x the time for pixels it throws
        # away; 320x320 gives the same network input up to resampling.
        if self.c1_px <= 0:
            return base
        c1 = msgspec.structs.replace(base.c1, width=self.c1_px, height=self.c1_px)
        return msgspec.structs.replace(base, c1=c1)

    # --- corridor bodies (collision-only, moved with the UAV)
    def _crop_tan(self, cfg: WorldConfig) -> float:
        return (200.0 / 320.0) * (cfg.c1.width / 2.0) / focal_px(cfg.c1)

    def _ensure_zones(self, world: Any) -> None:
        if self._client == world.client:
            return
        c, k = self.corridor, self._crop_tan(world.config)
        mx = world.config.c1.mount_xyz[0]
        z0, z1 = -c.below_m, c.above_m
        # The visible corridor: x in [near, far], |y| <= min(half width, tan * (x - camera x)), as a convex hull.
        xs = sorted({c.near_m, min(c.far_m, max(c.near_m, mx + c.half_width_m / k)), c.far_m})
        verts = [[x, s * min(c.half_width_m, k * (x - mx)), z] for x in xs for s in (-1, 1) for z in (z0, z1)]
        seen = pb.createCollisionShape(pb.GEOM_MESH, vertices=verts, physicsClientId=world.client)
        blind = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[c.far_m / 2, c.half_width_m, (z1 - z0) / 2], physicsClientId=world.client
        )
        self._zones = {
            "seen": pb.createMultiBody(0.0, seen, -1, [0, 0, -80], physicsClientId=world.client),
            "full": pb.createMultiBody(0.0, blind, -1, [0, 0, -80], physicsClientId=world.client),
        }
        self._client = world.client

    def _place_zones(self, world: Any) -> None:
        s = world.uav
        q = (0.0, 0.0, math.sin(s.yaw / 2), math.cos(s.yaw / 2))
        c = self.corridor
        mid = (c.above_m - c.below_m) / 2
        cy, sy = math.cos(s.yaw), math.sin(s.yaw)
        pb.resetBasePositionAndOrientation(self._zones["seen"], [s.x, s.y, s.z], q, physicsClientId=world.client)
        pb.resetBasePositionAndOrientation(
            self._zones["full"],
            [s.x + cy * c.far_m / 2, s.y + sy * c.far_m / 2, s.z + mid],
            q,
            physicsClientId=world.client,
        )

    def _hits(self, world: Any, zone: str, within_m: float = 0.0) -> list[tuple[int, float, float]]:
        """(uid, forward distance, lateral offset) of each body within `within_m` of the zone."""
        s = world.uav
        out = []
        for uid in world.movable():
            if world.kinds.get(uid) not in ("obstacle", "ugv"):
                continue
            pts = pb.getClosestPoints(self._zones[zone], uid, within_m, physicsClientId=world.client)
            if not pts:
                continue
            px, py = np.mean([p[6][0] for p in pts]), np.mean([p[6][1] for p in pts])
            dx, dy = px - s.x, py - s.y
            fwd = math.cos(s.yaw) * dx + math.sin(s.yaw) * dy
            pos, _ = pb.getBasePositionAndOrientation(uid, physicsClientId=world.client)
            bx, by = pos[0] - s.x, pos[1] - s.y
            lat = -math.sin(s.yaw) * bx + math.cos(s.yaw) * by  # the body's centre, left positive
            out.append((uid, float(fwd), float(lat)))
        return out

    # --- scenes
    def _draw(self, world: Any, rng: np.random.Generator, positive: bool, seed: int) -> Scene:
        scene: Scene = world.sample_scene(rng, seed)
        x, y, _, yaw = scene.uav
        if self.aligned_floor_share > 0 and rng.random() < self.aligned_floor_share and world.config.floor_textures:
            # The floor quads are axis-aligned, so their lines run along world x and y.
            quarter = float(rng.integers(4)) * math.pi / 2.0
            yaw = quarter + math.radians(float(rng.uniform(-ALIGNED_DEG, ALIGNED_DEG)))
            scene = msgspec.structs.replace(scene, floor=int(rng.choice(LINED_FLOORS)))
        z = float(rng.uniform(*self.uav_z))
        c, k = self.corridor, self._crop_tan(world.config)
        mx = world.config.c1.mount_xyz[0]
        cy, sy = math.cos(yaw), math.sin(yaw)

        def at(fwd: float, lat: float) -> tuple[float, float]:
            return x + cy * fwd - sy * lat, y + sy * fwd + cy * lat

        obstacles = list(scene.obstacles)
        ugvs = list(scene.ugvs)
        tall = (z - c.below_m + 0.15, z + 1.0)
        if positive:
            fwd = float(rng.uniform(c.near_m + 0.3, c.far_m - 0.1))
            w = min(c.half_width_m, k * (fwd - mx))
            lat = float(rng.uniform(-w, w))
            ox, oy = at(fwd + 0.2, lat)
            if z - c.below_m < HUSKY_TOP_M - 0.05 and rng.random() < 0.3:
                ugvs.append(Trajectory(kind="parked", x=ox, y=oy, yaw=float(rng.uniform(-math.pi, math.pi)), speed=0.0))
            else:
                obstacles.append(self._obstacle(rng, ox, oy, tall))
        elif self.ugv_below_share > 0 and rng.random() < self.ugv_below_share:
            z = float(rng.uniform(max(self.uav_z[0], HUSKY_TOP_M + c.below_m + c.clear_m + 0.1), self.uav_z[1]))
            fwd = float(rng.uniform(c.near_m + 0.2, c.far_m + 0.5))
            w = min(c.half_width_m, k * max(fwd - mx, 0.0))
            ux, uy = at(fwd + 0.2, float(rng.uniform(-w, w)))
            # First, so the scene's UGV cap never drops it.
            ugvs.insert(0, Trajectory(kind="parked", x=ux, y=uy, yaw=float(rng.uniform(-math.pi, math.pi)), speed=0.0))
        elif self.open_share > 0 and rng.random() < self.open_share:
            obstacles = []
        else:
            for _ in range(int(rng.integers(1, 3))):
                mode = rng.random()
                fwd = float(rng.uniform(c.near_m + 0.3, c.far_m + 1.5))
                if mode < 0.5:  # beside the corridor
                    lat = float(rng.choice([-1, 1])) * float(rng.uniform(c.half_width_m + 0.55, 1.8))
                    obstacles.append(self._obstacle(rng, *at(fwd, lat), tall))
                elif mode < 0.75:  # beyond it
                    lat = float(rng.uniform(-c.half_width_m, c.half_width_m))
                    obstacles.append(self._obstacle(rng, *at(c.far_m + float(rng.uniform(0.6, 2.5)), lat), tall))
                else:  # under it: too low to reach the UAV
                    lat = float(rng.uniform(-c.half_width_m, c.half_width_m))
                    low = (0.15, max(0.2, z - c.below_m - c.clear_m - 0.05))
                    obstacles.append(self._obstacle(rng, *at(fwd, lat), low))
        return msgspec.structs.replace(
            scene,
            uav=(x, y, z, yaw),
            obstacles=tuple(obstacles[: world.config.max_obstacles]),
            ugvs=tuple(ugvs[: world.config.max_ugvs]),
        )

    @staticmethod
    def _obstacle(rng: np.random.Generator, x: float, y: float, height: tuple[float, float]) -> Obstacle:
        h = float(rng.uniform(*height))
        grey = float(rng.uniform(0.1, 0.9))
        if rng.random() < 0.5:
            size = (float(rng.uniform(0.25, 0.9)), float(rng.uniform(0.25, 0.9)), h)
            return Obstacle(kind="box", x=x, y=y, yaw=float(rng.uniform(-math.pi, math.pi)), size=size, grey=grey)
        r = float(rng.uniform(0.06, 0.3))
        return Obstacle(kind="pillar", x=x, y=y, size=(r, r, h), grey=grey)

    def _park_zones(self, world: Any) -> None:
        # The EGL renderer draws collision-only bodies in some frames: the zones must be out of view at render time.
        for uid in self._zones.values():
            pb.resetBasePositionAndOrientation(uid, [0, 0, -80], [0, 0, 0, 1], physicsClientId=world.client)

    def label(self, world: Any) -> dict[str, Any] | None:
        """The frame's label, or None when a body sits where the crop cannot see it."""
        self._ensure_zones(world)
        self._place_zones(world)
        try:
            return self._label(world)
        finally:
            self._park_zones(world)

    def _label(self, world: Any) -> dict[str, Any] | None:
        seen = self._hits(world, "seen")
        seen_ids = {h[0] for h in seen}
        if any(h[0] not in seen_ids for h in self._hits(world, "full")):
            return None
        c = self.corridor
        if not seen and self._hits(world, "seen", c.clear_m):
            return None  # a near miss: inside the dead band between the classes
        if not seen:
            return {
                "collision": 0,
                "steering": 0.0,
                "distance_m": -1.0,
                "lateral_m": 0.0,
                "uav_z": round(world.uav.z, 3),
                "blocker": "",
            }
        uid, fwd, lat = min(seen, key=lambda h: h[1])
        strength = 0.3 + 0.7 * float(np.clip((c.far_m - fwd) / (c.far_m - c.near_m), 0.0, 1.0))
        steering = -strength if lat >= 0 else strength  # body on the left -> steer right (negative)
        return {
            "collision": 1,
            "steering": round(steering, 4),
            "distance_m": round(fwd, 3),
            "lateral_m": round(lat, 3),
            "uav_z": round(world.uav.z, 3),
            "blocker": world.names[uid],
        }

    def sample(self, world: Any, rng: np.random.Generator, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        """One frame: (C1 image (H, W) uint8, label row). Positives on even indices, negatives on odd."""
        positive = index % 2 == 0
        lab: dict[str, Any] | None = None
        for _ in range(self.max_tries):
            world.reset(scene=self._draw(world, rng, positive, seed=int(rng.integers(2**31))))
            lab = self.label(world)
            if lab is not None and bool(lab["collision"]) == positive:
                break
        if lab is None:  # never happens in practice; a blind scene would otherwise be written unlabelled
            raise RuntimeError(f"collision task: no clean scene after {self.max_tries} tries (frame {index})")
        image, _ = world.render("c1", boxes=False)
        return image, lab
