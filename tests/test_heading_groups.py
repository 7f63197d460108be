"""The eval's error groups: which rows count as overlapping, partly hidden, at the border or plain."""

from __future__ import annotations

import numpy as np
import pytest

from services.heading.dataset import Rows
from services.heading.groups import group_table, row_groups


def _rows(xyxy: list[list[float]], image: list[str], visible: list[float]) -> Rows:
    n = len(xyxy)
    return Rows(
        frame=np.arange(n),
        split=np.full(n, "test"),
        image=np.array(image),
        width=np.full(n, 640),
        height=np.full(n, 480),
        xyxy=np.array(xyxy, float),
        heading_deg=np.zeros(n),
        occluded=np.zeros(n, bool),
        cut_off=np.zeros(n, bool),
        extra={"visible_frac": np.array(visible)},
    )


def test_rows_fall_in_the_groups_that_describe_them() -> None:
    rows = _rows(
        [
            [100, 100, 200, 150],  # overlaps the next one in the same image
            [150, 100, 250, 150],
            [150, 100, 250, 150],  # the same box in another image: alone there
            [300, 300, 400, 350],  # partly hidden
            [1, 200, 60, 240],  # at the left edge
        ],
        ["a.png", "a.png", "b.png", "b.png", "c.png"],
        [1.0, 0.9, 1.0, 0.6, 1.0],
    )
    g = row_groups(rows, rows.xyxy)
    assert g["overlap"].tolist() == [True, True, False, False, False]
    assert g["hidden"].tolist() == [False, False, False, True, False]
    assert g["border"].tolist() == [False, False, False, False, True]
    assert g["plain"].tolist() == [False, False, True, False, False]
    # The border group follows the boxes the model was given, not the true ones.
    moved = rows.xyxy.copy()
    moved[2] = [400, 100, 639, 150]
    assert row_groups(rows, moved)["border"].tolist() == [False, False, True, False, True]


def test_group_table_counts_only_the_kept_rows() -> None:
    rows = _rows([[100, 100, 200, 150], [150, 100, 250, 150], [300, 300, 400, 350]], ["a", "a", "a"], [1.0, 1.0, 1.0])
    keep = np.array([True, False, True])
    table = group_table(row_groups(rows, rows.xyxy), keep, np.array([0.5, -0.1]))
    assert table["overlap"] == {"n": 1, "mae_deg": 0.5, "max_abs_deg": 0.5}
    assert table["plain"]["n"] == 1 and table["plain"]["max_abs_deg"] == pytest.approx(0.1)
    assert table["border"]["n"] == 0 and np.isnan(table["border"]["mae_deg"])
