"""Where a heading model's errors are: the evaluated rows split into the kinds of scene that cost the most.

The tail of the error comes from a few kinds of row, not from the bulk, so `eval heading` reports each apart:
- `overlap`: the UGV's true box overlaps another UGV's at IoU >= OVERLAP_IOU (a detector box may take in both);
- `hidden`: under HARD_VISIBLE of the UGV is visible (partly behind another body, yet not flagged; crop.py);
- `border`: the box used (the detector's, with `--boxes detector`) is within BORDER_PX of the image's edge;
- `plain`: none of these.
A row can be in several of the first three groups.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.detector.metrics import overlapping as overlapping_in_image
from services.heading.crop import HARD_VISIBLE
from services.heading.dataset import Rows, image_groups

OVERLAP_IOU = 0.1
BORDER_PX = 3.0  # near the border, not cut off by it (dataset.BORDER_PX)


def overlapping(rows: Rows, min_iou: float = OVERLAP_IOU) -> np.ndarray:
    """(N,) bool: another UGV in the same image (flagged ones count: they are still in the picture) overlaps."""
    out = np.zeros(len(rows), bool)
    for idx in image_groups(rows):
        out[idx] = overlapping_in_image(rows.xyxy[idx], min_iou)
    return out


def row_groups(rows: Rows, xyxy: np.ndarray) -> dict[str, np.ndarray]:
    """Masks over every row of `rows`; `xyxy` are the boxes the model was given."""
    groups = {"overlap": overlapping(rows)}
    if "visible_frac" in rows.extra:
        groups["hidden"] = rows.extra["visible_frac"] < HARD_VISIBLE
    groups["border"] = (
        (xyxy[:, 0] < BORDER_PX)
        | (xyxy[:, 1] < BORDER_PX)
        | (xyxy[:, 2] > rows.width - BORDER_PX)
        | (xyxy[:, 3] > rows.height - BORDER_PX)
    )
    groups["plain"] = ~np.any(np.stack(list(groups.values())), axis=0)
    return groups


def group_table(groups: dict[str, np.ndarray], keep: np.ndarray, err: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per group: n, MAE and max abs error over the kept rows (`err` holds one error per kept row)."""
    out: dict[str, dict[str, Any]] = {}
    for name, mask in groups.items():
        e = np.abs(err[mask[keep]])
        out[name] = {
            "n": int(e.size),
            "mae_deg": float(e.mean()) if e.size else float("nan"),
            "max_abs_deg": float(e.max()) if e.size else float("nan"),
        }
    return out
