"""Scene sampling: obstacles kept off the UGVs' paths when asked, and the original draws when not."""

from __future__ import annotations

import math

import msgspec
import numpy as np

from services.sim.bodies import HUSKY_HALF_M
from services.sim.config import WorldConfig
from services.sim.scene import path_points, sample_scene


def _min_gap(scene, duration_s: float) -> float:  # type: ignore[no-untyped-def]
    """The smallest distance between an obstacle's bounding circle and a UGV's footprint circle over the paths."""
    gaps = [math.inf]
    for tr in scene.ugvs:
        pts = path_points(tr, duration_s)
        for ob in scene.obstacles:
            radius = math.hypot(ob.size[0], ob.size[1]) / 2 if ob.kind == "box" else ob.size[0]
            d = float(np.min(np.hypot(pts[:, 0] - ob.x, pts[:, 1] - ob.y)))
            gaps.append(d - radius - math.hypot(*HUSKY_HALF_M))
    return min(gaps)


def test_obstacles_keep_clear_of_ugv_paths_when_asked() -> None:
    base = WorldConfig(ugv_count=(3, 3), obstacle_count=(3, 3), ugv_speed_mps=(0.1, 0.4))
    clear = msgspec.structs.replace(base, obstacle_path_clear_s=45.0)
    before = [sample_scene(base, np.random.default_rng([s, 1]), s) for s in range(40)]
    after = [sample_scene(clear, np.random.default_rng([s, 1]), s) for s in range(40)]
    assert min(_min_gap(sc, 45.0) for sc in before) < 0  # without it some UGV drives through an obstacle
    assert min(_min_gap(sc, 45.0) for sc in after) > 0.1
    assert sum(len(sc.obstacles) for sc in after) > 0.8 * sum(len(sc.obstacles) for sc in before)


def test_path_points_follow_the_trajectory() -> None:
    from services.sim.config import Trajectory

    pts = path_points(Trajectory(kind="straight", x=1.0, y=2.0, yaw=math.pi / 2, speed=0.5), 4.0)
    np.testing.assert_allclose(pts[0], [1.0, 2.0])
    np.testing.assert_allclose(pts[-1], [1.0, 4.0], atol=1e-6)
