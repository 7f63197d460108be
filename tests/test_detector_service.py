"""Detector service: the core's contract (newest per vehicle, batching, valid=False when blind) and the real
service process answering Frames with Detections over a Zenoh router."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import torch
from conftest import uavugv, wait_until
from detector_synth import one_torch_thread  # noqa: F401

from schemas import Detections, Frame, Header
from services.detector.core import DetectorCore
from services.detector.infer import export_onnx
from services.detector.model import YOLO, config_for
from services.runtime import Node, NodeSettings


def frame(seq: int, w: int = 64, h: int = 48, data: bytes | None = None) -> Frame:
    return Frame(
        header=Header(stamp_ns=1_000 + seq, seq=seq, source="camera"),
        camera="c1",
        width=w,
        height=h,
        encoding="mono8",
        data=bytes(w * h) if data is None else data,
    )


class FakeModel:
    def __init__(self) -> None:
        self.calls: list[int] = []

    def __call__(self, imgs: list[np.ndarray]) -> list[np.ndarray]:
        self.calls.append(len(imgs))
        return [np.array([[1, 2, 30, 40, 0.9, 0]], np.float32) for _ in imgs]


def test_core_newest_per_vehicle_in_one_batch() -> None:
    model = FakeModel()
    core = DetectorCore(model, clock_ns=lambda: 10**9)
    out = core.update([("uav1", frame(1)), ("uav2", frame(7)), ("uav1", frame(2))])
    assert model.calls == [2]  # both vehicles' newest frames in one batch
    assert [(v, d.frame_seq) for v, d in out] == [("uav1", 2), ("uav2", 7)]
    assert core.skipped == 1
    d = out[0][1]
    assert d.header.valid and d.width == 64 and d.height == 48
    assert d.boxes[0].bbox_xyxy_px == (1.0, 2.0, 30.0, 40.0) and d.boxes[0].confidence == np.float32(0.9)
    assert core.update([("uav1", frame(3))])[0][1].header.seq == 1  # per-vehicle output sequence
    assert core.metrics()["frames"] == 3


def test_core_marks_outputs_invalid_when_blind() -> None:
    def broken(imgs: list[np.ndarray]) -> list[np.ndarray]:
        raise RuntimeError("no runtime")

    for model in (None, broken):
        ((_, d),) = DetectorCore(model).update([("uav1", frame(5))])
        assert not d.header.valid and d.boxes == [] and d.frame_seq == 5
    core = DetectorCore(FakeModel())
    out = core.update([("uav1", frame(1, data=b"short")), ("uav2", frame(2))])
    assert [d.header.valid for _, d in out] == [False, True]
    assert core.invalid == 1


def test_service_answers_frames_over_zenoh(router: str, tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = YOLO(config_for("tiny")).eval()
    onnx_path = export_onnx(model, 64, tmp_path / "tiny.onnx")
    proc = uavugv(
        "run",
        "detector",
        "--connect",
        router,
        "--weights",
        str(onnx_path),
        "--fleet",
        "--threads",
        "1",
        "--duration-s",
        "60",
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    got: list[tuple[str, Detections]] = []
    try:
        s = NodeSettings(connect=[router])
        with Node("test", s, install_signals=False) as node:
            inbox = node.subscribe("detections", vehicle="*", newest_only=False)
            pubs = {v: node.publisher("frame_c1", vehicle=v) for v in ("uav1", "uav2")}
            seq = iter(range(10**6))

            def spin_once() -> bool:
                n = next(seq)
                for pub in pubs.values():
                    pub.put(frame(n, 96, 64, data=bytes(range(256)) * 24))
                got.extend(inbox.drain())
                vehicles = {key.split("/")[1] for key, _ in got}
                return vehicles == {"uav1", "uav2"}

            wait_until(spin_once, 60, "Detections for both vehicles")
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err.decode()[-2000:]
    key, det = got[0]
    assert key.endswith("/detector/detections")
    assert det.header.valid and det.width == 96 and det.height == 64 and det.frame_seq >= 0
