"""A short closed loop in the simulated lab: the controller must find, align on, approach and land on a UGV.

Truth inputs from geometry keep it fast; one trial renders small frames so the rendering path runs too.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("pybullet")

from services.evaluate import closedloop as cl  # noqa: E402

TRUTH = "detector=truth,heading=truth,collision=truth,landing=truth"


def run(capsys: pytest.CaptureFixture[str], tmp: Path, *extra: str) -> dict[str, object]:
    rc = cl.main(["--json", "--out", str(tmp), "--inputs", TRUTH, *extra])
    assert rc == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")][-1]
    return dict(json.loads(line))


def test_closed_loop_trials_succeed(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = run(capsys, tmp_path, "--trials", "3", "--seed", "2")
    assert out["trials"] == 3
    assert out["success_rate"] == 1.0 and out["landing_success_rate"] == 1.0 and out["collisions"] == 0
    assert out["inputs"] == {"detector": "truth", "heading": "truth", "collision": "truth", "landing": "truth"}
    assert float(out["alignment_mae_deg"]) < 1.0  # type: ignore[arg-type]
    for name in ("summary.csv", "summary.md", "worst_trial.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert out["replay"] == {}  # nothing failed, nothing to replay


def test_a_failed_trial_is_given_its_replay_command(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = run(capsys, tmp_path, "--trials", "2", "--seed", "5", "--max-time-s", "0.3", "--no-plot")
    assert out["success_rate"] == 0.0  # no trial lands in 0.3 s
    replay = out["replay"]
    assert isinstance(replay, dict) and set(replay) == {"5", "6"}
    assert (
        replay["6"]
        == f"uavugv eval closed-loop --trials 1 --seed 6 --world-seed 5 --inputs {TRUTH} --max-time-s 0.3 --no-plot"
    )
    assert replay["6"] in (tmp_path / "summary.md").read_text()


def test_closed_loop_with_rendered_frames(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = run(
        capsys,
        tmp_path,
        "--trials",
        "1",
        "--seed",
        "13",
        "--render",
        "always",
        "--c1-size",
        "128",
        "--c2-size",
        "64",
        "--no-plot",
    )
    assert out["success_rate"] == 1.0


def test_world_seed_defaults_to_the_run_seed_and_can_be_set(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The world seed draws the floor textures the models see: a trial replays only in its run's world."""
    built: list[int] = []
    real = cl.make_world
    monkeypatch.setattr(cl, "make_world", lambda tc, seed: built.append(seed) or real(tc, seed))
    assert run(capsys, tmp_path, "--trials", "1", "--seed", "5", "--no-plot")["world_seed"] == 5
    assert run(capsys, tmp_path, "--trials", "1", "--seed", "6", "--world-seed", "4", "--no-plot")["world_seed"] == 4
    assert built == [5, 4]


def test_closed_loop_refuses_a_bad_controller_setting(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert cl.main(["--trials", "1", "--out", str(tmp_path), "--set", "max_vx_mps=99"]) == 2
    assert "max_vx_mps" in capsys.readouterr().err


def test_closed_loop_over_zenoh_matches_inproc(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """The controller as a real process behind a router, stepped in lockstep on simulation time."""
    inproc = run(capsys, tmp_path / "a", "--trials", "1", "--seed", "4", "--no-plot")
    zenoh = run(capsys, tmp_path / "b", "--trials", "1", "--seed", "4", "--no-plot", "--transport", "zenoh")
    assert zenoh["transport"] == "zenoh" and zenoh["success_rate"] == 1.0
    assert zenoh["outcomes"] == inproc["outcomes"]
    assert zenoh["alignment_mae_deg"] == pytest.approx(inproc["alignment_mae_deg"], abs=0.05)


def test_trial_scenes_keep_ugvs_clear_of_obstacles_and_of_each_other_for_the_trial() -> None:
    tc = cl.TrialConfig(max_time_s=30.0)
    cfg = cl.world_config(tc, 7)
    assert cfg.seed == 7
    assert cfg.obstacle_path_clear_s == cfg.ugv_path_clear_s == 30.0
