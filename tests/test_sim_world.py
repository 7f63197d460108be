"""The simulated lab as a library: camera geometry, mask boxes, labels, kinematics, collisions, determinism."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pybullet as pb
import pytest

from services.sim.config import CameraConfig, Obstacle, Scene, Trajectory, WorldConfig
from services.sim.geometry import camera_pose, gl_matrices, project, relative_heading_deg, wrap_deg
from services.sim.world import World

SMALL = CameraConfig(width=160, height=160, fov_deg=60.0, pitch_deg=20.0)


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    with World(
        WorldConfig(
            seed=5, c1=SMALL, c2=CameraConfig(width=96, height=96, fov_deg=70, pitch_deg=90, mount_xyz=(0, 0, -0.12))
        )
    ) as w:
        yield w


def parked(x: float, y: float, yaw: float = 0.0) -> Trajectory:
    return Trajectory(kind="parked", x=x, y=y, yaw=yaw, speed=0.0)


def test_matrices_match_pybullet() -> None:
    pose = camera_pose((1.0, 2.0, 1.5), 0.7, SMALL)
    view, proj = gl_matrices(pose, SMALL)
    ref_view = pb.computeViewMatrix(pose.eye.tolist(), (pose.eye + pose.forward).tolist(), pose.up.tolist())
    ref_proj = pb.computeProjectionMatrixFOV(SMALL.fov_deg, 1.0, SMALL.near_m, SMALL.far_m)
    np.testing.assert_allclose(view, ref_view, atol=1e-5)
    np.testing.assert_allclose(proj, ref_proj, atol=1e-5)


def test_steps_and_renders(world: World) -> None:
    world.reset(seed=11)
    img, boxes = world.render("c1")
    assert img.shape == (160, 160) and img.dtype == np.uint8 and img.std() > 1.0
    c2, _ = world.render("c2")
    assert c2.shape == (96, 96)
    before = [(t.x, t.y) for t in world.truth()]
    world.step(0.5)
    after = [(t.x, t.y) for t in world.truth()]
    assert world.time_s == pytest.approx(0.5)
    assert len(before) >= 1 and before != after  # the UGVs drive
    names = {p.body for p in world.poses()}
    assert "uav" in names and {t.name for t in world.truth()} <= names


def test_mask_box_matches_projected_box_corners(world: World) -> None:
    # A box's silhouette is bounded by its projected corners, so the mask box must equal their extent.
    obs = Obstacle(kind="box", x=4.0, y=0.6, yaw=0.4, size=(0.8, 0.5, 0.9), grey=0.3)
    world.reset(scene=Scene(seed=0, uav=(0.0, 0.0, 1.5, 0.0), c1_pitch_deg=20.0, obstacles=(obs,)))
    _, boxes = world.render("c1")
    (box,) = [b for b in boxes if b.kind == "obstacle"]
    c, s = math.cos(obs.yaw), math.sin(obs.yaw)
    corners = np.array(
        [
            [obs.x + c * dx - s * dy, obs.y + s * dx + c * dy, z]
            for dx in (-0.4, 0.4)
            for dy in (-0.25, 0.25)
            for z in (0.0, 0.9)
        ]
    )
    uv = project(corners, world.camera_pose("c1"), world.config.c1)
    expect = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max())
    assert np.abs(np.array(box.xyxy, float) - np.array(expect)).max() <= 2.0, (box, expect)


def test_labels_match_atan2_on_hand_made_cases(world: World) -> None:
    cases = [  # (uav x, y, yaw deg), (ugv x, y), expected theta, expected relative heading
        ((0.0, 0.0, 0.0), (3.0, 3.0), 45.0, 45.0),
        ((0.0, 0.0, 90.0), (3.0, 3.0), 45.0, -45.0),
        ((1.0, 1.0, 0.0), (-2.0, 1.0), 180.0, 180.0),
        ((0.0, 0.0, 170.0), (-3.0, -3.0 * math.tan(math.radians(10.0))), -170.0, 20.0),
        ((2.0, -1.0, -30.0), (2.0, 4.0), 90.0, 120.0),
    ]
    for (ux, uy, uyaw), (gx, gy), theta, rel in cases:
        world.reset(
            scene=Scene(seed=0, uav=(ux, uy, 1.5, math.radians(uyaw)), c1_pitch_deg=20.0, ugvs=(parked(gx, gy),))
        )
        (t,) = world.truth()
        assert t.theta_deg == pytest.approx(wrap_deg(theta), abs=1e-9)
        assert t.rel_heading_deg == pytest.approx(rel, abs=1e-9)
        assert -180.0 < t.rel_heading_deg <= 180.0
    assert wrap_deg(-180.0) == 180.0 and wrap_deg(540.0) == 180.0
    assert relative_heading_deg((0, 0), 0.0, (-1.0, -0.0)) == 180.0


def test_ugv_box_and_occlusion(world: World) -> None:
    scene = Scene(seed=0, uav=(0.0, 0.0, 1.5, 0.0), c1_pitch_deg=20.0, ugvs=(parked(5.0, 0.0, 0.5),))
    world.reset(scene=scene)
    _, boxes = world.render("c1")
    (ugv,) = [b for b in boxes if b.kind == "ugv"]
    assert not ugv.occluded and not ugv.cut_off and ugv.visible_frac == 1.0
    # The box centre lies on the projection of the Husky's centre (within a few pixels).
    centre = project(np.array([[5.0, 0.0, 0.2]]), world.camera_pose("c1"), world.config.c1)[0]
    assert abs((ugv.x1 + ugv.x2) / 2 - centre[0]) < 4 and abs((ugv.y1 + ugv.y2) / 2 - centre[1]) < 4
    wall = Obstacle(kind="box", x=3.0, y=0.0, size=(0.3, 2.0, 1.2), grey=0.4)
    world.reset(scene=Scene(seed=0, uav=scene.uav, c1_pitch_deg=20.0, ugvs=scene.ugvs, obstacles=(wall,)))
    _, boxes = world.render("c1")
    hidden = [b for b in boxes if b.kind == "ugv"]
    assert not hidden or (hidden[0].occluded and hidden[0].visible_frac < 0.5)


def test_uav_kinematics_lag_and_limits(world: World) -> None:
    world.reset(scene=Scene(seed=0, uav=(0.0, 0.0, 1.5, math.pi / 2), c1_pitch_deg=20.0))
    world.apply_command(1.0, 0.0, 0.0, 0.0)  # forward, facing +y
    world.step(0.25)
    assert 0.5 < world.uav.v_body[0] < 0.75  # one time constant: 1 - 1/e of the command
    world.step(2.75)
    tau = world.config.uav_tau_s
    assert world.uav.y == pytest.approx(3.0 - tau * (1 - math.exp(-3.0 / tau)), abs=0.02)
    assert abs(world.uav.x) < 1e-9
    world.apply_command(10.0, 10.0, 5.0, 9.0)
    world.step(3.0)
    cfg = world.config
    assert math.hypot(*world.uav.v_body[:2]) <= cfg.uav_max_speed_mps + 1e-9
    assert world.uav.v_body[2] <= cfg.uav_max_vz_mps + 1e-9
    assert world.uav.v_body[3] <= cfg.uav_max_yaw_rate_radps + 1e-9


def test_collisions(world: World) -> None:
    obs = Obstacle(kind="pillar", x=2.0, y=0.0, size=(0.2, 0.2, 2.0))
    world.reset(
        scene=Scene(seed=0, uav=(0.0, 0.0, 1.5, 0.0), c1_pitch_deg=20.0, obstacles=(obs,), ugvs=(parked(0.0, 4.0),))
    )
    assert world.collisions() == []
    world.set_uav_pose(2.0, 0.3, 1.0, 0.0)
    assert [c.body for c in world.collisions()] == ["obstacle0"]
    world.set_uav_pose(0.0, 4.0, 0.45, 0.0)
    assert "ugv0" in [c.body for c in world.collisions()]
    world.set_uav_pose(5.0, 5.0, 0.05, 0.0)
    assert [c.body for c in world.collisions()] == ["floor"]


def test_same_seed_same_frames(world: World) -> None:
    frames = []
    for _ in range(2):
        world.reset(seed=42)
        world.step(0.3)
        img, boxes = world.render("c1")
        frames.append((img, boxes, world.truth()))
    assert np.array_equal(frames[0][0], frames[1][0])
    assert frames[0][1] == frames[1][1] and frames[0][2] == frames[1][2]
    world.reset(seed=43)
    assert not np.array_equal(world.render("c1")[0], frames[0][0])


def test_a_frame_without_boxes_is_the_same_frame(world: World) -> None:
    """Frames that need no boxes skip the segmentation mask (a faster render): the pixels must not change."""
    frames = []
    for boxes in (True, False):
        world.reset(seed=42)
        world.step(0.3)
        img, found = world.render("c1", boxes=boxes)
        frames.append(img)
        assert bool(found) == boxes
    assert np.array_equal(frames[0], frames[1])


def test_amodal_box_is_the_box_with_nothing_in_front() -> None:
    cfg = WorldConfig(seed=5, c1=SMALL, amodal_boxes=True)
    ugvs = (parked(5.0, 0.0, 0.5),)
    post = Obstacle(kind="box", x=3.0, y=0.35, size=(0.3, 0.6, 1.2), grey=0.4)  # hides the UGV's left side
    with World(cfg) as w:
        w.reset(scene=Scene(seed=0, uav=(0.0, 0.0, 1.5, 0.0), c1_pitch_deg=20.0, ugvs=ugvs))
        (alone,) = [b for b in w.render("c1")[1] if b.kind == "ugv"]
        w.reset(scene=Scene(seed=0, uav=(0.0, 0.0, 1.5, 0.0), c1_pitch_deg=20.0, ugvs=ugvs, obstacles=(post,)))
        (hidden,) = [b for b in w.render("c1")[1] if b.kind == "ugv"]
    assert alone.amodal == alone.xyxy  # nothing in front: the amodal box is the visible box
    assert hidden.visible_frac < 0.9 and hidden.x1 > alone.x1  # the post hides the left part
    assert hidden.amodal == alone.xyxy  # ...and the amodal box is the whole UGV's, as if the post were not there
