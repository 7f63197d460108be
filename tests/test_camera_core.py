"""Camera core without transport: sources, grayscale resize, intrinsics from a field of view."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from services.camera.core import CameraCore, SourceError, intrinsics_from_fov, open_source


def write_images(folder: Path, n: int, size: tuple[int, int] = (48, 64)) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        # Written out of order: the source must read them sorted by name.
        j = n - 1 - i
        cv2.imwrite(str(folder / f"{j:03d}.png"), np.full((*size, 3), 10 * j, np.uint8))


def test_folder_is_read_sorted_and_rewinds(tmp_path: Path) -> None:
    write_images(tmp_path, 3)
    (tmp_path / "notes.txt").write_text("not an image")
    src = open_source(str(tmp_path))
    values = [int(src.read()[0, 0, 0]) for _ in range(3)]  # type: ignore[index]
    assert values == [0, 10, 20]
    assert src.read() is None
    assert src.rewind()
    assert int(src.read()[0, 0, 0]) == 0  # type: ignore[index]


def test_video_file_frames(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48), True)
    for i in range(4):
        w.write(np.full((48, 64, 3), 60 * i, np.uint8))
    w.release()
    src = open_source(str(path))
    frames = []
    while (img := src.read()) is not None:
        frames.append(img)
    assert len(frames) == 4
    assert src.rewind() and src.read() is not None
    src.close()


@pytest.mark.parametrize("spec,message", [("", "no camera source"), ("/no/such/clip.mp4", "does not exist")])
def test_missing_source_is_refused(spec: str, message: str) -> None:
    with pytest.raises(SourceError, match=message):
        open_source(spec)


def test_empty_folder_and_unreadable_file_are_refused(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match="holds no images"):
        open_source(str(tmp_path))
    bogus = tmp_path / "bogus.mp4"
    bogus.write_bytes(b"this is not a video")
    with pytest.raises(SourceError):
        src = open_source(str(bogus))
        src.read()


def test_core_makes_gray_resized_bytes() -> None:
    core = CameraCore(width=32, height=16)
    bgr = np.zeros((48, 64, 3), np.uint8)
    bgr[:, :, 2] = 255  # pure red: luma 0.299 * 255
    data = core.update(bgr)
    assert len(data) == 32 * 16
    assert set(data) == {76}
    gray = np.arange(16 * 32, dtype=np.uint16).reshape(16, 32).astype(np.uint8)
    assert core.update(gray) == gray.tobytes()  # right size and one channel: passed through untouched


def test_intrinsics_from_fov() -> None:
    k = intrinsics_from_fov(640, 480, 90.0)
    assert math.isclose(k.fx, 320.0) and k.fx == k.fy
    assert (k.cx, k.cy) == (320.0, 240.0)
