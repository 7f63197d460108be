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


def _ugvs_overlap(scene, duration_s: float) -> bool:  # type: ignore[no-untyped-def]
    from services.sim.footprints import overlap, path_poses

    poses = [path_poses(tr, duration_s) for tr in scene.ugvs]
    return any(overlap(poses[i], poses[j]).any() for i in range(len(poses)) for j in range(i + 1, len(poses)))


def test_ugvs_keep_clear_of_each_other_when_asked() -> None:
    base = WorldConfig(ugv_count=(3, 3), ugv_pair_share=0.5)
    clear = msgspec.structs.replace(base, ugv_path_clear_s=4.0)
    before = [sample_scene(base, np.random.default_rng([s, 1]), s) for s in range(60)]
    after = [sample_scene(clear, np.random.default_rng([s, 1]), s) for s in range(60)]
    assert sum(_ugvs_overlap(sc, 4.0) for sc in before) >= 3  # without it some drive through each other
    assert not any(_ugvs_overlap(sc, 4.0) for sc in after)
    assert sum(len(sc.ugvs) for sc in after) > 0.9 * sum(len(sc.ugvs) for sc in before)
    # A scene that was clear already is drawn the same either way, so old seeds mostly replay.
    same = sum(a == b for a, b in zip(before, after, strict=True) if not _ugvs_overlap(a, 4.0))
    assert same >= 0.8 * sum(not _ugvs_overlap(a, 4.0) for a in before)


def test_footprint_overlap_matches_hand_cases() -> None:
    from services.sim.footprints import overlap

    a = np.array([[0.0, 0.0, 0.0]] * 4)
    # Side by side 0.70 m apart (the Husky is 0.692 m wide): clear; 0.68 m: touching wheels; in line at 1.0 m
    # (1.01 m long): overlapping bumpers; the second one turned 90 deg at 0.86 m in line: clear.
    b = np.array([[0.0, 0.70, 0.0], [0.0, 0.68, 0.0], [1.0, 0.0, 0.0], [0.86, 0.0, math.pi / 2]])
    assert overlap(a, b).tolist() == [False, True, True, False]
    assert overlap(a[:1], b[:1], margin=0.01).tolist() == [True]


def test_meetings_counts_frames_whose_ugvs_are_inside_each_other(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from services.sim.meetings import count

    head = "frame,ugv,ugv_x,ugv_y,ugv_yaw_deg,occluded,cut_off\n"
    rows = [
        "0,ugv0,0.0,0.0,0.0,0,0",  # frame 0: two Huskies 0.5 m apart, one inside the other
        "0,ugv1,0.5,0.0,0.0,1,0",
        "1,ugv0,0.0,0.0,0.0,0,0",  # frame 1: side by side 0.8 m apart, clear
        "1,ugv1,0.0,0.8,0.0,0,1",
        "2,ugv0,0.0,0.0,90.0,0,0",  # frame 2: alone
    ]
    (tmp_path / "frames.csv").write_text(head + "\n".join(rows) + "\n")
    got = count(tmp_path)
    assert (got["frames"], got["meeting_frames"], got["rows"], got["rows_in_meetings"]) == (3, 1, 5, 2)
    assert (got["flagged"], got["flagged_in_meetings"]) == (2, 1)
    assert count(tmp_path, margin=0.1)["meeting_frames"] == 2  # 0.8 m apart meets with 10 cm all round
