"""Landing service: the core's contract (fresh / stale / wrong input) and the real process over Zenoh."""

from __future__ import annotations

import signal
import subprocess
import threading
from pathlib import Path

import numpy as np
import torch
from conftest import uavugv, wait_until

from schemas.messages import Frame, Header, LandingStatus
from services.common.checkpoint import save_checkpoint
from services.landing.core import Estimate, LandingCore
from services.landing.model import PRESETS, PadNet
from services.runtime import Node, NodeSettings


class FakeEstimator:
    def __init__(self) -> None:
        self.calls = 0

    def estimate(self, gray: np.ndarray) -> Estimate:
        self.calls += 1
        return Estimate(True, 0.9, 1.5, -0.25, 0.2)  # offset out of range on purpose: the core clips it


def frame(seq: int, stamp_ns: int, camera: str = "c2", value: int = 51, size: int = 64) -> Frame:
    return Frame(
        header=Header(stamp_ns=stamp_ns, seq=seq, source="camera"),
        camera=camera,  # type: ignore[arg-type]
        width=size,
        height=size,
        encoding="mono8",
        data=bytes([value]) * (size * size),
    )


def test_core_fresh_stale_and_wrong_frames() -> None:
    est = FakeEstimator()
    core = LandingCore(est, max_age_s=0.3)
    now = 10_000_000_000
    assert core.stale(now)
    out = core.update(frame(7, now - 10_000_000), now)
    assert out.header.valid and out.frame_seq == 7 and out.pad_visible and out.offset_x == 1.0
    assert out.offset_y == -0.25 and out.size == 0.2 and out.confidence == 0.9
    assert not core.stale(now + 100_000_000) and core.stale(now + 400_000_000)
    old = core.update(frame(8, now - 500_000_000), now)
    assert not old.header.valid and old.frame_seq == 8 and not old.pad_visible and est.calls == 1
    assert not core.update(frame(9, now, camera="c1"), now).header.valid
    assert core.rejected == 2


def tiny_checkpoint(path: Path) -> Path:
    torch.manual_seed(0)
    model = PadNet(PRESETS["tiny"])
    return save_checkpoint(path, "landing", model.state_dict(), PRESETS["tiny"].to_dict(), {}, {})


def test_service_over_zenoh(router: str, tmp_path: Path) -> None:
    ckpt = tiny_checkpoint(tmp_path / "tiny.pt")
    proc = uavugv(
        "run",
        "landing",
        "--connect",
        router,
        "--weights",
        str(ckpt),
        "--backend",
        "torch",
        "--max-age-s",
        "0.5",
        "--period-s",
        "0.05",
        "--duration-s",
        "60",
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    got: list[LandingStatus] = []
    try:
        with Node("test", NodeSettings(connect=[router]), install_signals=False) as node:
            inbox = node.subscribe("landing")
            pub = node.publisher("frame_c2")
            stop = threading.Event()

            def collect() -> None:
                while not stop.is_set():
                    node.wake.wait(0.05)
                    node.wake.clear()
                    got.extend(m for _, m in inbox.drain())

            t = threading.Thread(target=collect)
            t.start()
            wait_until(lambda: any(not m.header.valid for m in got), 30, "invalid outputs before any frame")
            seqs = iter(range(1000, 2000))

            def send_and_check() -> bool:
                pub.put(
                    Frame(
                        header=pub.header(), camera="c2", width=320, height=320, encoding="mono8", data=bytes(320 * 320)
                    )
                )
                next(seqs)
                return any(m.header.valid for m in got)

            wait_until(send_and_check, 30, "a valid LandingStatus for a frame")
            valid = [m for m in got if m.header.valid]
            assert valid[0].frame_seq < pub.seq and 0.0 <= valid[0].confidence <= 1.0
            n = len(got)
            wait_until(lambda: any(not m.header.valid for m in got[n:]), 10, "invalid outputs once frames stop")
            stop.set()
            t.join(5)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stderr:
            proc.stderr.close()
