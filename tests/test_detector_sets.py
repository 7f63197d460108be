"""`eval detector-sets`: every set scored as `eval detector --split all` scores it, against #4's targets."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from detector_synth import make_dataset, one_torch_thread  # noqa: F401

from services.common.checkpoint import save_checkpoint
from services.detector.evaluate import run_eval
from services.detector.model import YOLO, config_for
from services.detector.sets import main


def _set(root: Path, name: str, seed: int) -> Path:
    data = make_dataset(root / name, n_train=1, n_val=2, size=96, seed=seed)
    (data / "frames.csv").write_text("frame,split,image\n")  # what makes a folder a set for --data
    return data


def test_each_set_scored_as_eval_detector_and_compared(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _set(tmp_path, "a", 0), _set(tmp_path, "b", 1)
    torch.manual_seed(0)
    model = YOLO(config_for("tiny")).eval()
    w = save_checkpoint(tmp_path / "t.pt", "detector", model.state_dict(), model.cfg.to_dict(), {"imgsz": 64}, {})
    args = ["--data", f"{a},{b}", "--weights", str(w), "--out", str(tmp_path / "out"), "--no-refine", "--json"]
    assert main(args) == 0
    report = json.loads(capsys.readouterr().out)
    assert [Path(s["data"]).name for s in report["sets"]] == ["a", "b"]
    one = run_eval(str(a), str(w), "all", None, "auto", 1, refine=None)
    assert report["sets"][0]["map50"] == one["map50"] and report["sets"][0]["map50_95"] == one["map50_95"]
    met = [s["meets"]["map50"] and s["meets"]["map50_95"] for s in report["sets"]]
    assert report["sets_meeting_all"] == sum(met)  # an untrained net meets neither target
    assert report["summary"]["map50"]["worst"] == min(s["map50"] for s in report["sets"])
    assert report["sets"][0]["on_nothing"] == one["on_nothing"]
    assert report["on_nothing"]["0.6"]["boxes"] == sum(s["on_nothing"]["0.6"]["boxes"] for s in report["sets"])
    assert (tmp_path / "out" / "sets.png").stat().st_size > 0
    old = tmp_path / "old.json"
    old.write_text(json.dumps(report))
    assert main([*args, "--against", str(old), "--merge-iou", "0.7"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["options"]["merge_iou"] == 0.7 and set(again["against"]["sets"]) == {"a", "b"}
    assert again["against"]["sets"]["a"]["before"]["map50"] == report["sets"][0]["map50"]


def test_bad_data_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--data", str(tmp_path / "nowhere")]) == 2
    assert "no frames.csv there" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--merge-iou", "1.5"])


def test_the_pair_splitter_option_is_scored_as_eval_detector_scores_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from services.detector.pairs_pass import PairsPass
    from services.heading.pairs import PairSplitter, build, save_splitter

    a = _set(tmp_path, "a", 0)
    torch.manual_seed(0)
    model = YOLO(config_for("tiny")).eval()
    w = save_checkpoint(tmp_path / "t.pt", "detector", model.state_dict(), model.cfg.to_dict(), {"imgsz": 64}, {})
    split = save_splitter(PairSplitter(build(8), width=8, threshold=0.0), tmp_path / "pairs.pt", {})  # splits every box
    args = ["--data", str(a), "--weights", str(w), "--out", str(tmp_path / "out"), "--no-refine", "--json"]
    assert main([*args, "--pairs", str(split), "--pairs-min-score", "0"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["options"]["pairs"] == {"weights": str(split), "min_score": 0.0, "threshold": None}
    one = run_eval(str(a), str(w), "all", None, "auto", 1, refine=None, pairs=PairsPass(split, 0.0))
    assert report["sets"][0]["map50"] == one["map50"] and report["sets"][0]["on_nothing"] == one["on_nothing"]
    assert one["pairs"]["min_score"] == 0.0
    with pytest.raises(FileNotFoundError, match="train heading-pairs"):
        run_eval(str(a), str(w), "all", None, "auto", 1, refine=None, pairs=PairsPass(tmp_path / "none.pt"))
