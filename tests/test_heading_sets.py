"""`uavugv eval heading-sets`: every set scored as `eval heading --split all` scores it, pooled from their rows,
judged against #5's targets per set; sets named by folder or recipe, with a clear error for one not made."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.heading import sets
from services.heading.baseline import Camera
from services.heading.eval import evaluate
from services.heading.model import Predictor
from services.heading.synth import generate, write

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def two_sets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    tmp = tmp_path_factory.mktemp("sets")
    cam = Camera.from_fov(640, 640)
    a = write(tmp / "a", generate(200, 4, cam), cam, 60.0)
    b = write(tmp / "b", generate(120, 5, cam), cam, 60.0)
    cmd = ["train", "heading", "--data", str(a), "--out", str(tmp / "run"), "--preset", "tiny"]
    subprocess.run([sys.executable, "-m", "services.cli", *cmd], cwd=ROOT, capture_output=True, timeout=120, check=True)
    return Path(a), Path(b), tmp / "run" / "heading.json"


def test_each_set_as_eval_heading_scores_it_and_pooled_from_the_rows(
    two_sets: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b, weights = two_sets
    argv = ["--data", f"{a},{b},{a}", "--weights", str(weights), "--boxes", "truth", "--out", str(tmp_path), "--json"]
    assert sets.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert [s["data"] for s in report["sets"]] == [str(a), str(b)]  # a set named twice is scored once
    alone_groups = []
    for entry in report["sets"]:
        alone = evaluate(entry["data"], Predictor.load(weights), ["all"], "truth")["all"]
        for key in ("n", "missed", "mae_deg", "rmse_deg", "max_abs_deg", "over_deg"):
            assert entry[key] == pytest.approx(alone[key], abs=1e-6), key
        assert entry["all_met"] == all(entry[k] <= v for k, v in sets.TARGETS.items())
        alone_groups.append(alone["groups"])
    pooled, parts = report["pooled"], report["sets"]
    assert set(pooled["groups"]) == set(alone_groups[0]) and "plain" in pooled["groups"]
    for name, g in pooled["groups"].items():  # each group pooled from the same rows eval heading groups
        assert g["n"] == sum(a[name]["n"] for a in alone_groups), name
        if g["n"]:
            top = max(a[name]["max_abs_deg"] for a in alone_groups if a[name]["n"])
            assert g["max_abs_deg"] == pytest.approx(top, abs=1e-5), name
    assert 0 < pooled["groups"]["plain"]["n"] <= pooled["n"]
    assert pooled["n"] == sum(s["n"] for s in parts)
    assert pooled["max_abs_deg"] == pytest.approx(max(s["max_abs_deg"] for s in parts), abs=1e-5)
    mae = sum(s["mae_deg"] * s["n"] for s in parts) / pooled["n"]
    rmse = np.sqrt(sum(s["rmse_deg"] ** 2 * s["n"] for s in parts) / pooled["n"])
    assert pooled["mae_deg"] == pytest.approx(mae, abs=1e-5) and pooled["rmse_deg"] == pytest.approx(rmse, abs=1e-5)
    assert pooled["over_deg"]["0.5"] == sum(s["over_deg"]["0.5"] for s in parts)
    assert report["sets_meeting_all"] == sum(s["all_met"] for s in parts)
    assert (tmp_path / "a.csv").exists() and Path(report["plot"]).stat().st_size > 5000


def test_episodes_past_the_max_target_are_counted_once(
    two_sets: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import csv
    import shutil

    a, _, weights = two_sets
    staged = tmp_path / "staged"  # set a with the sim's episode column: frames 0-3 one scene, 4-7 the next, ...
    shutil.copytree(a, staged)
    with (a / "frames.csv").open(newline="") as f:
        records = list(csv.DictReader(f))
    with (staged / "frames.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*records[0], "episode"])
        w.writeheader()
        w.writerows({**r, "episode": int(r["frame"]) // 4} for r in records)
    argv = ["--data", f"{a},{staged}", "--weights", str(weights), "--boxes", "truth", "--out", str(tmp_path / "o")]
    assert sets.main([*argv, "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    plain, entry = report["sets"]
    assert "episodes_over_0.5" not in report["pooled"]  # pooled only when every set has episodes
    assert plain["episodes_over_0.5"] is None  # no episodes in the set
    with (tmp_path / "o" / "staged.csv").open(newline="") as f:
        frames = {int(r["frame"]) for r in csv.DictReader(f) if abs(float(r["error_deg"])) > 0.5}
    scenes = len({f // 4 for f in frames})
    assert entry["over_deg"]["0.5"] > scenes > 0  # the tiny model errs in several frames of a scene
    assert entry["episodes_over_0.5"] == scenes


def test_unknown_or_unmade_sets_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert sets.main(["--data", str(tmp_path / "nothing"), "--out", str(tmp_path)]) == 2
    assert "no frames.csv there" in capsys.readouterr().err
    assert sets.main(["--data", "heading_ho37", "--root", str(tmp_path), "--out", str(tmp_path)]) == 2
    assert f"uavugv dataset make heading_ho37 --root {tmp_path}" in capsys.readouterr().err


def test_against_an_earlier_report_per_set_and_pooled(
    two_sets: tuple[Path, Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a, b, weights = two_sets
    base = ["--weights", str(weights), "--boxes", "truth", "--json"]
    assert sets.main(["--data", str(a), "--out", str(tmp_path / "one"), *base]) == 0
    (tmp_path / "one.json").write_text(capsys.readouterr().out)
    argv = ["--data", f"{a},{b}", "--out", str(tmp_path / "two"), "--against", str(tmp_path / "one.json"), *base]
    assert sets.main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    cmp = report["against"]
    assert list(cmp["sets"]) == [a.name]  # b is not in the old report
    assert cmp["pairs"] == json.loads((tmp_path / "one.json").read_text())["pairs"]  # named on the figure's ticks
    assert sets._pairs("runs/pairs_p3/heading_pairs.pt") == " + pairs_p3/heading_pairs.pt" and sets._pairs(None) == ""
    assert cmp["sets"][a.name]["now"] == cmp["sets"][a.name]["before"]  # the same model on the same set
    assert cmp["sets"][a.name]["now"]["max_abs_deg"] == report["sets"][0]["max_abs_deg"]
    assert "pooled" not in cmp  # the old report pooled other sets
    assert cmp["sets_meeting_all"]["now"] == cmp["sets_meeting_all"]["before"] == int(report["sets"][0]["all_met"])
    missing = ["--data", str(a), "--out", str(tmp_path / "three"), "--against", str(tmp_path / "missing.json"), *base]
    assert sets.main(missing) == 2  # refused before any set is scored
    assert "missing.json" in capsys.readouterr().err
