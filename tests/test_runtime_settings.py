"""Settings: CLI > environment > file > defaults; a bad value exits 2 with a message naming the setting."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import msgspec
import pytest
from msgspec import Meta

from services.runtime import NodeSettings, SettingsError, build_settings, load_settings


class DemoSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    rate_hz: Annotated[float, Meta(gt=0.0, le=100.0)] = 10.0
    label: str = "default"
    flip: bool = False
    max_frames: int | None = None


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    for var in list(os.environ):
        if var.startswith("UAVUGV_"):
            monkeypatch.delenv(var)


def _file(tmp_path: Path, text: str, name: str = "demo.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_precedence_cli_over_env_over_file_over_defaults(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _file(tmp_path, 'rate_hz = 20.0\nlabel = "file"\nflip = true\n')
    assert load_settings(DemoSettings, "demo", []).rate_hz == 10.0
    assert load_settings(DemoSettings, "demo", ["--config", cfg]).rate_hz == 20.0
    monkeypatch.setenv("UAVUGV_RATE_HZ", "30")
    s = load_settings(DemoSettings, "demo", ["--config", cfg])
    assert (s.rate_hz, s.label, s.flip) == (30.0, "file", True)
    monkeypatch.setenv("UAVUGV_DEMO_RATE_HZ", "35")  # the service-specific variable beats the shared one
    assert load_settings(DemoSettings, "demo", ["--config", cfg]).rate_hz == 35.0
    s = load_settings(DemoSettings, "demo", ["--config", cfg, "--rate-hz", "40", "--no-flip", "--label", "cli"])
    assert (s.rate_hz, s.label, s.flip) == (40.0, "cli", False)
    # The file may also come from the environment.
    monkeypatch.setenv("UAVUGV_CONFIG", cfg)
    assert load_settings(DemoSettings, "demo", []).label == "file"


def test_types_from_strings_and_lists(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UAVUGV_CONNECT", "tcp/10.0.0.1:7447,tcp/10.0.0.2:7447")
    monkeypatch.setenv("UAVUGV_FLIP", "true")
    monkeypatch.setenv("UAVUGV_MAX_FRAMES", "5")
    s = load_settings(DemoSettings, "demo", [])
    assert s.connect == ["tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447"] and s.flip is True and s.max_frames == 5
    s = load_settings(DemoSettings, "demo", ["--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2"])
    assert s.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"]  # the CLI replaces, it does not append
    assert s.zenoh().connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")
    assert load_settings(DemoSettings, "demo", []).zenoh().connect == ("tcp/10.0.0.1:7447", "tcp/10.0.0.2:7447")


def test_per_service_table_in_a_shared_json_file(tmp_path: Path) -> None:
    cfg = _file(tmp_path, '{"demo": {"rate_hz": 12.5, "vehicle": "ugv2"}}', "all.json")
    s = load_settings(DemoSettings, "demo", ["--config", cfg])
    assert (s.rate_hz, s.vehicle) == (12.5, "ugv2")


@pytest.mark.parametrize(
    ("argv", "env", "file_text", "named"),
    [
        (["--rate-hz", "500"], {}, None, "rate_hz"),
        (["--rate-hz", "nan"], {}, None, "rate_hz"),
        (["--rate-hz", "fast"], {}, None, "rate_hz"),
        (["--vehicle", "UAV 1"], {}, None, "vehicle"),
        (["--status-period-s", "0"], {}, None, "status_period_s"),
        ([], {"UAVUGV_MAX_FRAMES": "many"}, None, "max_frames"),
        ([], {"UAVUGV_FLIP": "maybe"}, None, "flip"),
        ([], {}, "rate_hz = -1.0\n", "rate_hz"),
        ([], {}, "no_such_setting = 1\n", "no_such_setting"),
        ([], {}, "rate_hz = [1,\n", "malformed"),
    ],
)
def test_bad_value_exits_2_naming_the_setting(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    env: dict[str, str],
    file_text: str | None,
    named: str,
) -> None:
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    if file_text is not None:
        argv = [*argv, "--config", _file(tmp_path, file_text)]
    with pytest.raises(SystemExit) as exc:
        load_settings(DemoSettings, "demo", argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert named in err, err


def test_bad_choice_and_missing_file_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        load_settings(DemoSettings, "demo", ["--mode", "satellite"])
    assert exc.value.code == 2 and "--mode" in capsys.readouterr().err
    with pytest.raises(SettingsError, match="cannot read"):
        build_settings(DemoSettings, "demo", {}, str(tmp_path / "missing.toml"), environ={})


def test_effective_settings_logged_once(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("INFO")
    s = load_settings(DemoSettings, "demo", ["--label", "logged"])
    lines = [r.getMessage() for r in caplog.records if "demo settings" in r.getMessage()]
    assert len(lines) == 1
    assert msgspec.json.encode(s).decode() in lines[0]


def test_build_settings_is_pure(tmp_path: Path) -> None:
    environ: dict[str, Any] = {"UAVUGV_LABEL": "env"}
    s = build_settings(DemoSettings, "demo", {"rate_hz": "7"}, None, environ=environ)
    assert (s.rate_hz, s.label) == (7.0, "env")


def test_one_file_for_every_service(tmp_path: Path) -> None:
    cfg = _file(tmp_path, 'vehicle = "ugv1"\nrate_hz = 5.0\n[demo]\nrate_hz = 8.0\n[other]\nunrelated = 1\n')
    s = load_settings(DemoSettings, "demo", ["--config", cfg])
    assert (s.vehicle, s.rate_hz) == ("ugv1", 8.0)  # shared key kept, own table wins, other tables ignored
    assert load_settings(DemoSettings, "camera", ["--config", cfg]).rate_hz == 5.0


def test_nice_lowers_the_service_process_priority() -> None:
    # In a child process, so the test runner keeps its own priority.
    import subprocess
    import sys

    code = (
        "import os\n"
        "from services.runtime import Node, NodeSettings\n"
        "before = os.nice(0)\n"
        "s = NodeSettings(mode='peer', connect=[], listen=['tcp/127.0.0.1:0'], nice=3)\n"
        "with Node('t', s, install_signals=False), Node('u', s, install_signals=False):\n"
        "    print(before, os.nice(0))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    before, after = map(int, out.stdout.split()[-2:])
    assert after == max(before, 3)  # at least 3, and a second node in the process adds nothing
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"nice": 20}, NodeSettings)
