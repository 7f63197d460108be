"""The tracker keeps stable IDs through a scripted crossing of two UGVs and a short occlusion."""

from __future__ import annotations

import numpy as np

from services.heading.smoothing import HeadingFilter, measure_lag
from services.heading.tracker import Tracker, iou_matrix


def box(cx: float, cy: float, w: float, h: float) -> list[float]:
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def scripted() -> list[list[tuple[str, list[float], float]]]:
    """Per frame: (true identity, box, score). A (near, big) drives right, B (far, small) drives left; while
    they overlap B is hidden behind A, then seen again at low confidence; later A vanishes for 4 frames."""
    frames = []
    for k in range(70):
        a = box(100 + 7 * k, 300 + 0.5 * k, 90, 56)
        b = box(560 - 7 * k, 290, 60, 38)
        dets: list[tuple[str, list[float], float]] = []
        if not 50 <= k < 54:
            dets.append(("A", a, 0.9))
        gap = abs((a[0] + a[2]) / 2 - (b[0] + b[2]) / 2)
        if gap > 60:
            dets.append(("B", b, 0.85 if gap > 100 else 0.3))  # partly hidden: a low score, ByteTrack's 2nd round
        frames.append(dets[::-1] if k % 2 else dets)  # detector order carries no identity
    return frames


def test_ids_survive_crossing_and_occlusion() -> None:
    tracker = Tracker()
    seen: dict[str, set[int]] = {"A": set(), "B": set()}
    hidden_b = 0
    for dets in scripted():
        boxes = np.array([d[1] for d in dets]).reshape(-1, 4)
        scores = np.array([d[2] for d in dets])
        hidden_b += not any(d[0] == "B" for d in dets)
        for t in tracker.update(boxes, scores):
            seen[dets[t.det_index][0]].add(t.track_id)
    assert hidden_b >= 4  # the script really hides B during the crossing
    assert len(seen["A"]) == 1 and len(seen["B"]) == 1, seen
    assert seen["A"] != seen["B"]


def test_a_new_ugv_gets_a_new_id_and_a_lost_one_expires() -> None:
    tracker = Tracker()
    tracker.update(np.array([box(100, 100, 50, 30)]), np.array([0.9]))
    out = tracker.update(np.array([box(102, 100, 50, 30), box(400, 300, 50, 30)]), np.array([0.9, 0.9]))
    assert [t.track_id for t in out] == [1]  # the new one is tentative for one frame
    out = tracker.update(np.array([box(104, 100, 50, 30), box(402, 300, 50, 30)]), np.array([0.9, 0.9]))
    assert sorted(t.track_id for t in out) == [1, 2]
    for _ in range(tracker.config.max_missed + 1):
        tracker.update(np.zeros((0, 4)), np.zeros(0))
    assert tracker.tracks == []


def test_iou_matrix() -> None:
    iou = iou_matrix(np.array([[0, 0, 10, 10]]), np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]]))
    np.testing.assert_allclose(iou, [[1.0, 50 / 150, 0.0]])


def test_smoothing_lag_is_measured() -> None:
    ab, ema = measure_lag("alpha_beta", 0.5, 0.1, 30.0), measure_lag("ema", 0.5, 0.0, 30.0)
    assert abs(ab.ramp_lag_ms) < 1.0  # alpha-beta follows a steady turn without a standing lag
    assert ema.ramp_lag_ms > 20.0  # an EMA of 0.5 trails by one frame (33 ms at 30 Hz)
    assert ab.noise_ratio < 1.0 and ema.noise_ratio < 1.0
    f = HeadingFilter("none")
    assert f.update(3.0, 0.0) == 3.0 and f.update(5.0, 0.1) == 5.0


def test_track_confidence_is_a_smoothed_score() -> None:
    tr = Tracker()
    box = np.array([[10.0, 10.0, 50.0, 40.0]])
    tr.update(box, np.array([0.9]))
    assert tr.tracks[0].confidence == 0.9  # the first score
    for _ in range(3):
        tr.update(box, np.array([0.3]))  # a low-scoring frame is matched in the second round
    expect = 0.9
    for _ in range(3):
        expect = 0.7 * expect + 0.3 * 0.3
    assert abs(tr.tracks[0].confidence - expect) < 1e-9 and tr.tracks[0].score == 0.3
