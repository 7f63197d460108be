"""Ingesting a real lab's recording: VICON CSV parsing, timestamp sync with tolerance, box-to-subject matching,
clear errors for malformed rows, and the filtering rules."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from services.sim.config import CameraConfig
from services.sim.filters import FilterConfig, filter_frames
from services.sim.geometry import camera_pose, project
from services.sim.ingest import main as ingest_main
from services.sim.ingest import parser
from services.sim.vicon import IngestError, read_vicon

W = H = 128
UGVS = {"HuskyA": (4.0, 1.0), "HuskyB": (5.0, -1.5)}  # lab positions, m
CAM = CameraConfig(width=W, height=H, fov_deg=60.0, pitch_deg=20.0, mount_xyz=(0.0, 0.0, 0.0))


def write_tracker_csv(path: Path, t_end: float, bad: str | None = None) -> None:
    """VICON Tracker-style export: preamble, subject-name row, column row, units row, data at 100 Hz (mm, deg)."""
    subjects = ["UAV", *UGVS]
    lines = ["Objects", "100", ",," + "".join(f"Global:{s},,,,,," for s in subjects),
             "Frame,Sub Frame," + "RX,RY,RZ,TX,TY,TZ," * len(subjects), ",," + "deg,deg,deg,mm,mm,mm," * len(subjects)]  # fmt: skip
    for f in range(int(t_end * 100) + 1):
        cells = [str(f), "0", "0", "0", "0", "0", "0", "1500"]
        for x, y in UGVS.values():
            cells += ["0", "0", "30", f"{x * 1000:.1f}", f"{y * 1000:.1f}", "0"]
        if bad and f == 3:
            cells[11] = bad  # HuskyA:TX
        lines.append(",".join(cells))
    path.write_text("\n".join(lines) + "\n")


def make_recording(tmp: Path, times: list[float], t_mocap_end: float) -> Path:
    (tmp / "frames").mkdir()
    (tmp / "labels").mkdir()
    pose = camera_pose((0.0, 0.0, 1.5), 0.0, CAM)
    rng = np.random.default_rng(0)
    with (tmp / "stamps.csv").open("w") as fh:
        fh.write("image,timestamp_s\n")
        for i, t in enumerate(times):
            img = rng.integers(0, 255, (H, W), dtype=np.uint8)  # sharp and never static: filters keep it
            cv2.imwrite(str(tmp / "frames" / f"f{i:03d}.png"), img)
            fh.write(f"f{i:03d}.png,{t}\n")
            lines = []
            for x, y in UGVS.values():  # label boxes around each UGV's projection, as an annotator would draw
                u, v = project(np.array([[x, y, 0.2]]), pose, CAM)[0]
                lines.append(f"0 {u / W:.6f} {v / H:.6f} {10 / W:.6f} {8 / H:.6f}")
            (tmp / "labels" / f"f{i:03d}.txt").write_text("\n".join(lines) + "\n")
    write_tracker_csv(tmp / "vicon.csv", t_mocap_end)
    return tmp


def run(tmp: Path, *extra: str) -> int:
    return ingest_main(["--frames", str(tmp / "frames"), "--timestamps", str(tmp / "stamps.csv"), "--vicon",
                        str(tmp / "vicon.csv"), "--labels", str(tmp / "labels"), "--ugv-subjects", "HuskyA,HuskyB",
                        "--episode-frames", "1", "--out", str(tmp / "out"), *extra])  # fmt: skip


def test_ingest_syncs_and_matches(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    times = [0.0, 0.104, 0.2, 0.3, 0.45, 0.6]  # mocap ends at 0.30 s: the last two frames have no sample near them
    make_recording(tmp_path, times, t_mocap_end=0.30)
    assert run(tmp_path) == 0
    report = capsys.readouterr().out
    assert '"frames": 6' in report and '"kept": 4' in report and '"no_mocap": 2' in report
    with (tmp_path / "out" / "frames.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8 and {r["ugv"] for r in rows} == {"ugv0", "ugv1"}
    for r in rows:
        x, y = UGVS["HuskyA" if r["ugv"] == "ugv0" else "HuskyB"]
        assert float(r["ugv_x"]) == pytest.approx(x) and float(r["ugv_y"]) == pytest.approx(y)  # mm -> m
        assert float(r["rel_heading_deg"]) == pytest.approx(math.degrees(math.atan2(y, x)), abs=1e-4)
        assert (tmp_path / "out" / r["image"]).exists()
    assert len(list((tmp_path / "out").glob("labels/*/*.txt"))) == 4


def test_vicon_rejects_malformed_rows(tmp_path: Path) -> None:
    write_tracker_csv(tmp_path / "vicon.csv", 0.1, bad="12x")
    with pytest.raises(IngestError, match=r"vicon\.csv:9: HuskyA:TX is not a number: '12x'"):
        read_vicon(tmp_path / "vicon.csv")
    short = tmp_path / "short.csv"
    short.write_text("Frame,Time,UAV:TX,UAV:TY,UAV:TZ\n1,0.0,1,2,3\n2,0.01,1,2\n")
    with pytest.raises(IngestError, match=r"short\.csv:3: expected at least 5 columns, got 4"):
        read_vicon(short)
    with pytest.raises(IngestError, match="no header row"):
        (tmp_path / "empty.csv").write_text("nothing here\n")
        read_vicon(tmp_path / "empty.csv")


def test_flat_vicon_with_quaternions(tmp_path: Path) -> None:
    p = tmp_path / "flat.csv"
    q = (0.0, 0.0, math.sin(0.25), math.cos(0.25))
    p.write_text("Frame,Time,UAV:TX,UAV:TY,UAV:TZ,UAV:QX,UAV:QY,UAV:QZ,UAV:QW\n"
                 f"0,0.0,1000,2000,1500,{q[0]},{q[1]},{q[2]},{q[3]}\n1,0.01,,,,,,,\n")  # fmt: skip
    m = read_vicon(p, rotation="quat")
    track = m.tracks["UAV"]
    assert track.times.tolist() == [0.0]  # the empty row: subject lost, not an error
    np.testing.assert_allclose(track.pos[0], [1.0, 2.0, 1.5])


def test_ingest_reports_bad_label_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_recording(tmp_path, [0.0, 0.1], t_mocap_end=0.2)
    (tmp_path / "labels" / "f001.txt").write_text("0 0.5 0.5 0.1 0.1\n0 0.5 nope 0.1 0.1\n")
    assert run(tmp_path) == 2
    assert "f001.txt:2: expected 'class cx cy w h'" in capsys.readouterr().err
    assert parser().parse_args(["--frames", "a", "--vicon", "b", "--labels", "c", "--out", "d"]).tolerance == 0.01


def test_filters_drop_blurry_static_and_duplicate() -> None:
    rng = np.random.default_rng(1)
    sharp = [rng.integers(0, 255, (96, 96), dtype=np.uint8) for _ in range(3)]
    blurry = cv2.GaussianBlur(sharp[0], (0, 0), 4)
    nudged = np.clip(sharp[0].astype(int) + (rng.random((96, 96)) < 0.3), 0, 255).astype(np.uint8)  # sensor noise
    frames = [(0, sharp[0]), (1, blurry), (2, nudged), (3, sharp[1]), (4, sharp[0]), (5, sharp[2])]
    report = filter_frames(frames, FilterConfig())
    assert report.kept == [0, 3, 5]
    assert report.dropped == {"blurry": [1], "static": [2], "duplicate": [4]}
