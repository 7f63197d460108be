"""Reading a landing dataset (`uavugv dataset generate --task landing`).

Layout: `DIR/frames.csv` (or `labels.csv`) with at least `image, split, pad_visible, offset_x, offset_y, size` (image relative to DIR).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from services.common.datasets import dataset_roots

LABEL_FILES = ("frames.csv", "labels.csv")


@dataclass
class LandingSet:
    images: list[np.ndarray]  # full-size (H, W) uint8 frames
    visible: np.ndarray  # (N,) float32 0/1
    target: np.ndarray  # (N, 3) float32: offset_x, offset_y, size
    kinds: list[str]
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)


def read_rows(root: Path) -> list[dict[str, str]]:
    for name in LABEL_FILES:
        path = root / name
        if path.is_file():
            with path.open(newline="") as f:
                rows = list(csv.DictReader(f))
            for col in ("image", "split", "pad_visible", "offset_x", "offset_y", "size"):
                if rows and col not in rows[0]:
                    raise ValueError(f"{path}: missing column {col!r}")
            return rows
    raise FileNotFoundError(
        f"{root}: no {' or '.join(LABEL_FILES)} (make one with uavugv dataset generate --task landing)"
    )


def load_landing(root: str | Path, split: str = "all", limit: int = 0) -> LandingSet:
    """One dataset, or several joined: `root` may be "DIR1,DIR2" (each split taken from each; `limit` per set)."""
    roots = dataset_roots(root)
    parts = [_load_one(r, split, limit) for r in roots]
    if len(parts) == 1:
        return parts[0]
    return LandingSet(
        images=[im for p in parts for im in p.images],
        visible=np.concatenate([p.visible for p in parts]),
        target=np.concatenate([p.target for p in parts]),
        kinds=[k for p in parts for k in p.kinds],
        names=[f"{r}/{n}" for r, p in zip(roots, parts, strict=True) for n in p.names],
    )


def _load_one(root: Path, split: str, limit: int) -> LandingSet:
    rows = [r for r in read_rows(root) if split == "all" or r["split"] == split]
    rows = rows[:limit] if limit > 0 else rows
    images = []
    for r in rows:
        img = cv2.imread(str(root / r["image"]), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(f"{root / r['image']}: unreadable image")
        images.append(img)
    return LandingSet(
        images=images,
        visible=np.array([float(r["pad_visible"]) for r in rows], np.float32),
        target=np.array(
            [[float(r["offset_x"]), float(r["offset_y"]), float(r["size"])] for r in rows], np.float32
        ).reshape(-1, 3),
        kinds=[r.get("kind", "") for r in rows],
        names=[r["image"] for r in rows],
    )
