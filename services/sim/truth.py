"""Ground truth a VICON room and a referee would give: mocap poses, per-UGV bearing labels, UAV contacts."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pybullet as pb

from schemas.messages import BodyPose
from services.sim.geometry import bearing_deg, quaternion_yaw, relative_heading_deg, yaw_quaternion
from services.sim.trajectory import rates

if TYPE_CHECKING:
    from services.sim.world import World


@dataclass(frozen=True)
class UgvTruth:
    name: str
    x: float
    y: float
    yaw_deg: float
    theta_deg: float  # the paper's label: atan2(ugv_y - uav_y, ugv_x - uav_x), lab frame
    rel_heading_deg: float  # theta minus the UAV's yaw, wrapped to (-180, 180]: REP-103, positive = left
    distance_m: float
    speed_mps: float


@dataclass(frozen=True)
class Contact:
    body: str
    distance_m: float  # negative = penetration


def mocap_poses(world: World, noise: bool) -> list[BodyPose]:
    cfg, out = world.config, []
    for uid in [world._uav, *[u for u, _ in world.active_ugvs()], *world._obstacles]:
        pos, orn = pb.getBasePositionAndOrientation(uid, physicsClientId=world.client)
        p = np.asarray(pos, np.float64)
        if noise and cfg.mocap_noise_m > 0:
            p = p + world._rng.normal(0.0, cfg.mocap_noise_m, 3)
        q = tuple(float(v) for v in orn)
        if noise and cfg.mocap_noise_deg > 0:
            q = yaw_quaternion(quaternion_yaw(orn) + math.radians(float(world._rng.normal(0.0, cfg.mocap_noise_deg))))
        out.append(
            BodyPose(
                body=world.names[uid],
                position_m=(float(p[0]), float(p[1]), float(p[2])),
                orientation_xyzw=(q[0], q[1], q[2], q[3]),
            )
        )
    return out


def ugv_truth(world: World) -> list[UgvTruth]:
    s, out = world.uav, []
    for i, t in enumerate(world._tracks):
        out.append(
            UgvTruth(
                name=f"ugv{i}",
                x=t.x,
                y=t.y,
                yaw_deg=math.degrees(t.yaw),
                theta_deg=bearing_deg((s.x, s.y), (t.x, t.y)),
                rel_heading_deg=relative_heading_deg((s.x, s.y), s.yaw, (t.x, t.y)),
                distance_m=math.hypot(t.x - s.x, t.y - s.y),
                speed_mps=rates(t.tr, world.time_s)[0],
            )
        )
    return out


def contacts(world: World, margin_m: float) -> list[Contact]:
    out = []
    for uid in [world._plane, *world.movable()]:
        pts = pb.getClosestPoints(world._uav, uid, margin_m, physicsClientId=world.client)
        if pts:
            out.append(Contact(world.names[uid], float(min(p[8] for p in pts))))
    return out
