"""Tiny synthetic detection data for the detector tests: textured rectangles on a noisy gray background,
written in the YOLO layout the simulator produces (images/<split>/*.png, labels/<split>/*.txt)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest


def make_image(rng: np.random.Generator, size: int, max_boxes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    img = (rng.normal(120, 12, (size, size))).clip(0, 255).astype(np.uint8)
    rows = []
    for _ in range(int(rng.integers(1, max_boxes + 1))):
        w, h = rng.uniform(0.15, 0.4, 2) * size
        x1, y1 = rng.uniform(0, size - w), rng.uniform(0, size - h)
        shade = int(rng.choice([30, 220]))
        cv2.rectangle(img, (int(x1), int(y1)), (int(x1 + w), int(y1 + h)), shade, -1)
        cv2.line(img, (int(x1), int(y1 + h / 2)), (int(x1 + w), int(y1 + h / 2)), 255 - shade, 2)
        x2, y2 = int(x1 + w), int(y1 + h)
        x1, y1 = int(x1), int(y1)
        rows.append([0, (x1 + x2 + 1) / 2 / size, (y1 + y2 + 1) / 2 / size, (x2 - x1 + 1) / size, (y2 - y1 + 1) / size])
    return img, np.array(rows, np.float32)


def make_dataset(root: Path, n_train: int = 8, n_val: int = 4, size: int = 96, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    for split, n in (("train", n_train), ("val", n_val), ("test", n_val)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            img, lab = make_image(rng, size)
            cv2.imwrite(str(root / "images" / split / f"{i:05d}.png"), img)
            np.savetxt(root / "labels" / split / f"{i:05d}.txt", lab, fmt="%d %.6f %.6f %.6f %.6f")
    return root


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Detector tests run single-threaded: on a shared 2-core machine extra threads only spin."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
