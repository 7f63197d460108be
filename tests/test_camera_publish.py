"""The camera service as a real process publishes Frames over a real router and exits on --max-frames."""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
from conftest import uavugv, wait_until

from schemas import Frame
from services.runtime import Node, NodeSettings


@contextmanager
def collect(router: str, name: str = "frame_c1") -> Iterator[list[tuple[str, Frame]]]:
    """Every frame of `name` that arrives, in order (FIFO, not newest-only, so none is skipped)."""
    got: list[tuple[str, Frame]] = []
    with Node("probe", NodeSettings(connect=[router]), install_signals=False) as node:
        inbox = node.subscribe(name, vehicle="*", newest_only=False)
        t = threading.Thread(
            target=node.spin, args=(lambda now: got.extend(inbox.drain()),), kwargs={"period_s": 0.05, "duration_s": 30}
        )
        t.start()
        try:
            yield got
        finally:
            node.stop.set()
            node.wake.set()
            t.join(5)


def camera(router: str, *args: str) -> subprocess.Popen[bytes]:
    return uavugv(
        "run", "camera", "--connect", router, "--rate-hz", "50", *args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )


def test_image_folder_publishes_n_frames_then_exits(router: str, tmp_path: Path) -> None:
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"{i:02d}.png"), np.full((30, 40, 3), 50 * i, np.uint8))
    with collect(router) as got:
        proc = camera(
            router,
            "--source",
            str(tmp_path),
            "--loop",
            "--max-frames",
            "7",
            "--width",
            "20",
            "--height",
            "10",
            "--fov-deg",
            "60",
        )
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out.decode()
        wait_until(lambda: len(got) >= 7, 10, "7 frames")
    assert len(got) == 7
    key, first = got[0]
    assert key == "uavugv/uav1/camera/c1"
    assert [f.header.seq for _, f in got] == list(range(7))
    stamps = [f.header.stamp_ns for _, f in got]
    assert stamps == sorted(stamps) and stamps[0] > 0
    assert (first.width, first.height, first.encoding, len(first.data)) == (20, 10, "mono8", 200)
    # Looping over three images: the fourth frame is the first image again.
    assert [f.data[0] for _, f in got[:4]] == [0, 50, 100, 0]
    assert first.intrinsics is not None and first.intrinsics.cx == 10.0


def test_video_ends_and_c2_topic(router: str, tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (32, 24), True)
    for i in range(5):
        w.write(np.full((24, 32, 3), 40 * i, np.uint8))
    w.release()
    with collect(router, "frame_c2") as got:
        proc = camera(router, "--source", str(path), "--camera", "c2", "--width", "32", "--height", "24")
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 0, out.decode()  # end of a video without --loop: a clean exit
        wait_until(lambda: len(got) >= 5, 10, "5 frames")
    assert len(got) == 5
    assert {k for k, _ in got} == {"uavugv/uav1/camera/c2"}
    assert all(f.camera == "c2" for _, f in got)


def test_missing_source_exits_2_with_message(tmp_path: Path) -> None:
    proc = uavugv(
        "run", "camera", "--source", str(tmp_path / "nope.mp4"), stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "nope.mp4" in out.decode() and "does not exist" in out.decode()
