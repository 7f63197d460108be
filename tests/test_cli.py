"""The `uavugv` command's own behaviour: a missing input file is one line naming the command, not a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.cli import main


def test_a_missing_dataset_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["eval", "heading", "--data", str(tmp_path / "nowhere"), "--json"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("uavugv eval heading: ") and "nowhere" in err and "uavugv dataset generate" in err
    assert "Traceback" not in err


def test_the_traceback_is_there_when_asked_for(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UAVUGV_TRACEBACK", "1")
    with pytest.raises(FileNotFoundError):
        main(["eval", "heading", "--data", str(tmp_path / "nowhere"), "--json"])


def test_bad_counts_and_sizes_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", "closed-loop", "--trials", "0"]) == 2
    assert "--trials 0: at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["bench", "detector", "--sizes", "320,17"])
    assert exc.value.code == 2 and "multiple of 32" in capsys.readouterr().err


def test_zero_epochs_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "heading", "--data", str(tmp_path), "--out", str(tmp_path / "run"), "--epochs", "0"])
    assert exc.value.code == 2 and "--epochs: 0: 1 or more" in capsys.readouterr().err
