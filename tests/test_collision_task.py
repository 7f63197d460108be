"""The collision task's labels on hand-made scenes: corridor geometry, the blind part, steering to the free side."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from services.sim.config import Obstacle, Scene, WorldConfig
from services.sim.tasks.collision import ALIGNED_DEG, LINED_FLOORS, CollisionTask
from services.sim.world import World


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    task = CollisionTask()
    with World(task.world_config(WorldConfig(seed=0, ugv_count=(1, 1), obstacle_count=(0, 0)))) as w:
        yield w


def label(world: World, *obstacles: Obstacle, z: float = 1.0) -> dict[str, object] | None:
    world.reset(scene=Scene(seed=0, uav=(0.0, 0.0, z, 0.0), c1_pitch_deg=20.0, obstacles=obstacles))
    return CollisionTask().label(world)


def pillar(x: float, y: float, h: float = 2.0, r: float = 0.15) -> Obstacle:
    return Obstacle(kind="pillar", x=x, y=y, size=(r, r, h))


def test_free_corridor(world: World) -> None:
    lab = label(world)
    assert lab is not None and lab["collision"] == 0 and lab["steering"] == 0.0


def test_obstacle_ahead_left_steers_right(world: World) -> None:
    lab = label(world, pillar(1.8, 0.15))
    assert lab is not None and lab["collision"] == 1 and float(lab["steering"]) < 0  # type: ignore[arg-type]
    lab = label(world, pillar(1.8, -0.15))
    assert lab is not None and lab["collision"] == 1 and float(lab["steering"]) > 0  # type: ignore[arg-type]


def test_nearer_obstacles_steer_harder(world: World) -> None:
    near, far = label(world, pillar(1.2, -0.05)), label(world, pillar(2.4, -0.05))
    assert near is not None and far is not None
    assert float(near["steering"]) > float(far["steering"]) > 0  # type: ignore[arg-type]


def test_beside_below_beyond_and_blind(world: World) -> None:
    beside = label(world, pillar(1.8, 1.5))
    assert beside is not None and beside["collision"] == 0
    assert label(world, pillar(1.8, 0.0, h=0.3)) == {**label(world), "uav_z": 1.0}  # too low to reach the UAV
    beyond = label(world, pillar(4.5, 0.0))
    assert beyond is not None and beyond["collision"] == 0
    assert label(world, pillar(0.9, 0.38, r=0.05)) is None  # in the corridor, outside what the crop sees
    assert label(world, pillar(1.8, 0.62, r=0.1)) is None  # a near miss: the dead band between the classes


def test_samples_are_balanced_and_deterministic(world: World) -> None:
    task = CollisionTask()
    a = [task.sample(world, np.random.default_rng([3, i]), i) for i in range(4)]
    b = [task.sample(world, np.random.default_rng([3, i]), i) for i in range(4)]
    assert [r["collision"] for _, r in a] == [1, 0, 1, 0]
    assert all(x[1] == y[1] for x, y in zip(a, b, strict=True))
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(a, b, strict=True))  # pixels too (World._warm_up)
    assert a[0][0].shape == (320, 320)


def test_open_share_draws_free_frames_with_no_obstacle(world: World) -> None:
    task = CollisionTask(open_share=1.0)
    for i in (1, 3):
        _, row = task.sample(world, np.random.default_rng([5, i]), i)
        assert row["collision"] == 0 and not world.scene.obstacles
    # Off by default, so datasets made before the option existed come out the same from their seeds.
    assert CollisionTask().open_share == 0.0


def test_ugv_below_share_draws_free_frames_with_a_ugv_ahead(world: World) -> None:
    task = CollisionTask(ugv_below_share=1.0)
    for i in (1, 3):
        _, row = task.sample(world, np.random.default_rng([6, i]), i)
        x, y, z, yaw = world.scene.uav
        ahead = [
            math.cos(yaw) * (u.x - x) + math.sin(yaw) * (u.y - y)
            for u in world.scene.ugvs
            if abs(-math.sin(yaw) * (u.x - x) + math.cos(yaw) * (u.y - y)) <= task.corridor.half_width_m
        ]
        assert row["collision"] == 0 and z > 1.1
        assert any(task.corridor.near_m < f < task.corridor.far_m + 0.8 for f in ahead)
    assert CollisionTask().ugv_below_share == 0.0  # off by default: older datasets keep their draws


def test_aligned_floor_share_faces_the_uav_along_a_lined_floor(world: World) -> None:
    task = CollisionTask(aligned_floor_share=1.0)
    labels = set()
    for i in range(6):
        _, row = task.sample(world, np.random.default_rng([7, i]), i)
        labels.add(row["collision"])
        yaw_deg = math.degrees(world.scene.uav[3]) % 90.0
        assert min(yaw_deg, 90.0 - yaw_deg) <= ALIGNED_DEG + 1e-6
        assert world.scene.floor in LINED_FLOORS
    assert labels == {0, 1}  # both classes: the lines must carry no evidence either way
    assert CollisionTask().aligned_floor_share == 0.0  # off by default: older datasets keep their draws
