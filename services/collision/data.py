"""Reading a collision dataset (`uavugv dataset generate --task collision`) into preprocessed crops.

Layout: `DIR/frames.csv` (or `labels.csv`) with at least `image, split, collision, steering` (image relative to DIR, grayscale).
Frames are preprocessed once (resize + bottom-centre crop) and kept as uint8, so an epoch is a tensor slice.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from services.collision.model import DroNetConfig, preprocess
from services.common.datasets import dataset_roots

LABEL_FILES = ("frames.csv", "labels.csv")
SPLITS = ("train", "val", "test")


@dataclass
class CollisionSet:
    images: np.ndarray  # (N, crop, crop) uint8
    steering: np.ndarray  # (N,) float32 in [-1, 1], positive = steer left
    collision: np.ndarray  # (N,) float32 in {0, 1}
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)


def label_file(root: Path) -> Path:
    for name in LABEL_FILES:
        if (root / name).is_file():
            return root / name
    raise FileNotFoundError(
        f"{root}: no {' or '.join(LABEL_FILES)} (make one with uavugv dataset generate --task collision)"
    )


def read_rows(root: Path) -> list[dict[str, str]]:
    path = label_file(root)
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    for col in ("image", "split", "collision", "steering"):
        if rows and col not in rows[0]:
            raise ValueError(f"{path}: missing column {col!r}")
    return rows


def load_collision(root: str | Path, cfg: DroNetConfig, split: str = "all") -> CollisionSet:
    """One dataset, or several joined: `root` may be "DIR1,DIR2" (each split taken from each)."""
    roots = dataset_roots(root)
    parts = [_load_one(r, cfg, split) for r in roots]
    if len(parts) == 1:
        return parts[0]
    return CollisionSet(
        images=np.concatenate([p.images for p in parts]),
        steering=np.concatenate([p.steering for p in parts]),
        collision=np.concatenate([p.collision for p in parts]),
        names=[f"{r}/{n}" for r, p in zip(roots, parts, strict=True) for n in p.names],
    )


def _load_one(root: Path, cfg: DroNetConfig, split: str) -> CollisionSet:
    rows = [r for r in read_rows(root) if split == "all" or r["split"] == split]
    crops = np.zeros((len(rows), cfg.crop, cfg.crop), dtype=np.uint8)
    for i, r in enumerate(rows):
        img = cv2.imread(str(root / r["image"]), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(f"{root / r['image']}: unreadable image")
        crops[i] = np.round(preprocess(img, cfg) * 255.0).astype(np.uint8)
    return CollisionSet(
        images=crops,
        steering=np.array([float(r["steering"]) for r in rows], dtype=np.float32),
        collision=np.array([float(r["collision"]) for r in rows], dtype=np.float32),
        names=[r["image"] for r in rows],
    )
