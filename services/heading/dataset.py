"""Reading a generated dataset's frames.csv into arrays, and the rule for which rows count.

One row per UGV per frame. Rows flagged `occluded` and boxes cut off by the image border are left out of
training and of the tables, and counted: the paper dropped such frames too, and a box that is cut off no
longer says where the UGV is.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

BORDER_PX = 1.0  # a box edge within this of the image border is "cut off"


@dataclass
class Rows:
    frame: np.ndarray  # (N,) int
    split: np.ndarray  # (N,) str
    image: np.ndarray  # (N,) str, relative to the dataset folder
    width: np.ndarray  # (N,) int
    height: np.ndarray  # (N,) int
    xyxy: np.ndarray  # (N, 4) float pixels
    heading_deg: np.ndarray  # (N,) float, REP-103 relative heading
    occluded: np.ndarray  # (N,) bool: flagged occluded and not cut off (so the two counts never overlap)
    cut_off: np.ndarray  # (N,) bool: the box touches the image border
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.frame)

    def take(self, mask: np.ndarray) -> Rows:
        return Rows(
            self.frame[mask],
            self.split[mask],
            self.image[mask],
            self.width[mask],
            self.height[mask],
            self.xyxy[mask],
            self.heading_deg[mask],
            self.occluded[mask],
            self.cut_off[mask],
            {k: v[mask] for k, v in self.extra.items()},
        )

    @property
    def clean(self) -> np.ndarray:
        return ~(self.occluded | self.cut_off)


def concat(parts: list[Rows]) -> Rows:
    """Rows of several datasets as one (a row's `image` stays relative to its own folder: keep per-folder work,
    such as reading crops, before joining)."""
    keys = set.intersection(*(set(r.extra) for r in parts))
    return Rows(
        *(np.concatenate([getattr(r, f) for r in parts]) for f in Rows.__dataclass_fields__ if f != "extra"),
        {k: np.concatenate([r.extra[k] for r in parts]) for k in sorted(keys)},
    )


def _bool(value: str) -> bool:
    return value.strip().lower() in ("1", "true", "yes", "y", "t")


def load_rows(data_dir: str | Path) -> Rows:
    path = Path(data_dir) / "frames.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} not found: generate a dataset first (uavugv dataset generate)")
    with path.open(newline="") as fh:
        records = list(csv.DictReader(fh))
    if not records:
        raise ValueError(f"{path} holds no rows")
    xyxy = np.array([[float(r[k]) for k in ("x1", "y1", "x2", "y2")] for r in records])
    width = np.array([int(float(r["width"])) for r in records])
    height = np.array([int(float(r["height"])) for r in records])
    cut = (
        (xyxy[:, 0] <= BORDER_PX)
        | (xyxy[:, 1] <= BORDER_PX)
        | (xyxy[:, 2] >= width - 1 - BORDER_PX)
        | (xyxy[:, 3] >= height - 1 - BORDER_PX)
    )
    if "cut_off" in records[0]:  # the sim says so itself (and folds it into `occluded`, its "flagged")
        cut = cut | np.array([_bool(r["cut_off"]) for r in records])
    occluded = np.array([_bool(r.get("occluded", "0")) for r in records]) & ~cut
    extra = {}
    for key in (
        "uav_yaw_deg",
        "theta_deg",
        "ugv_x",
        "ugv_y",
        "uav_x",
        "uav_y",
        "distance_m",
        "ugv_yaw_deg",
        "uav_z",
        "pitch_deg",
        "episode",
        "visible_frac",
    ):
        if key in records[0]:
            extra[key] = np.array([float(r[key]) for r in records])
    return Rows(
        frame=np.array([int(float(r["frame"])) for r in records]),
        split=np.array([r["split"].strip() for r in records]),
        image=np.array([r.get("image", "") for r in records]),
        width=width,
        height=height,
        xyxy=xyxy,
        heading_deg=np.array([float(r["rel_heading_deg"]) for r in records]),
        occluded=occluded,
        cut_off=cut,
        extra=extra,
    )


def image_groups(rows: Rows) -> list[np.ndarray]:
    """Row indices per image, images in name order, rows in their own order within one."""
    order = np.argsort(rows.image, kind="stable")
    starts = np.flatnonzero(np.r_[True, rows.image[order][1:] != rows.image[order][:-1]])
    return np.split(order, starts[1:])


def select(rows: Rows, split: str) -> Rows:
    """Rows of one split ('train', 'val', 'test') or of every split ('all')."""
    return rows if split == "all" else rows.take(rows.split == split)
