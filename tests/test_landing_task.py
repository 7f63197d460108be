"""The landing task's labels: the projected pad against the rendered pad, offsets, size, the kinds it draws."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest

from services.sim.bodies import PAD_SIZE_M
from services.sim.config import Scene, Trajectory, WorldConfig
from services.sim.geometry import focal_px
from services.sim.tasks.landing import CLOSE_HEIGHT_M, KINDS, PAD_Z, LandingTask
from services.sim.world import World


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    with World(LandingTask().world_config(WorldConfig(seed=0))) as w:
        yield w


def test_pad_straight_below_is_centred(world: World) -> None:
    task = LandingTask()
    h = 1.5
    uav = (2.0, 1.0, PAD_Z + 0.12 + h, 0.3)
    lab = task.measure(world.config, uav, [(2.0, 1.0, 0.7)])
    assert lab["pad_visible"] == 1 and lab["visible_frac"] == 1.0
    assert abs(lab["offset_x"]) < 1e-3 and abs(lab["offset_y"]) < 1e-3
    expect = focal_px(world.config.c2) * PAD_SIZE_M / h / world.config.c2.width
    assert lab["size"] == pytest.approx(expect, rel=0.01)


def test_label_matches_the_rendered_pad(world: World) -> None:
    task = LandingTask()
    ugv = Trajectory(kind="parked", x=3.0, y=-1.0, yaw=0.4, speed=0.0)
    uav = (3.3, -0.8, PAD_Z + 0.12 + 1.2, -0.5)
    world.reset(scene=Scene(seed=1, uav=uav, c1_pitch_deg=20.0, ugvs=(ugv,)))
    lab = task.measure(world.config, uav, [(ugv.x, ugv.y, ugv.yaw)])
    assert lab == task.measure_world(world)
    _, boxes = world.render("c2")
    pad = next(b for b in boxes if b.kind == "pad")
    w = world.config.c2.width
    cx, cy = (pad.x1 + pad.x2) / 2, (pad.y1 + pad.y2) / 2
    assert lab["pad_visible"] == 1
    assert abs((cx - w / 2) / (w / 2) - lab["offset_x"]) < 0.03 and abs((cy - w / 2) / (w / 2) - lab["offset_y"]) < 0.03


def test_pad_out_of_view_is_not_visible(world: World) -> None:
    lab = LandingTask().measure(world.config, (0.0, 0.0, 2.0, 0.0), [(6.0, 0.0, 0.0)])
    assert lab["pad_visible"] == 0 and lab["visible_frac"] == 0.0 and lab["size"] == 0.0


def test_each_kind_is_drawn_as_labelled(world: World) -> None:
    task = LandingTask()
    rows = [task.sample(world, np.random.default_rng([5, i]), i)[1] for i in range(len(KINDS))]
    assert [r["kind"] for r in rows] == list(KINDS)
    for r in rows:
        assert r["pad_visible"] == int(r["kind"] in ("full", "partial", "pad_decoy")), r
        if r["kind"] == "partial":
            assert task.visible_min <= r["visible_frac"] < 0.98
        if r["kind"] in ("slice", "decoy_slice"):
            assert 0 < r["visible_frac"] <= task.slice_max
    assert math.isfinite(sum(r["size"] for r in rows))


def test_a_chosen_kind_cycle_is_followed_and_bad_kinds_refused(world: World) -> None:
    task = LandingTask(kinds=("decoy", "full"))
    rows = [task.sample(world, np.random.default_rng([6, i]), i)[1] for i in range(3)]
    assert [r["kind"] for r in rows] == ["decoy", "full", "decoy"]
    assert [r["pad_visible"] for r in rows] == [0, 1, 0]
    with pytest.raises(ValueError, match="landing kinds"):
        LandingTask(kinds=("full", "ring"))


def test_heights_cover_the_last_half_metre() -> None:
    task = LandingTask()
    rng = np.random.default_rng(0)
    h = np.array([task._height(rng) for _ in range(4000)])
    lo, hi = task.height_m
    assert h.min() >= lo and h.max() <= hi
    # log-uniform: the share below 0.9 m is log(0.9/0.3) / log(3.0/0.3) = 0.477
    assert abs((h < 0.9).mean() - math.log(0.9 / lo) / math.log(hi / lo)) < 0.03


def test_close_frames_fill_the_view_and_stay_visible(world: World) -> None:
    # The last metre of a descent: the pad spans over half of C2's width, often running past its edges, and is
    # still labelled visible (at least `visible_min` of it in view) with its centre near the image centre.
    task = LandingTask(kinds=("close",))
    rows = [task.sample(world, np.random.default_rng([7, i]), i)[1] for i in range(4)]
    lo, hi = CLOSE_HEIGHT_M
    for r in rows:
        assert r["kind"] == "close" and r["pad_visible"] == 1, r
        assert r["visible_frac"] >= task.visible_min and r["size"] > 0.5, r
        assert lo <= r["height_m"] <= hi and max(abs(r["offset_x"]), abs(r["offset_y"])) < 0.7, r
