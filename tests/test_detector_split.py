"""The merged-box split after NMS (services/detector/split.py), on hand-made candidate boxes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from services.detector.infer import nms, nms_postprocess
from services.detector.split import DEFAULT_SPLIT, split_merged

# Two UGVs side by side, and the union of the two: the network's three boxes for seed 27's frame 189.
UNION, LEFT, RIGHT = [177, 204, 297, 245], [173, 205, 261, 244], [208, 204, 297, 246]


def run(boxes: list[list[float]], scores: list[float], iou: float = 0.45) -> list[list[float]]:
    xyxy, score = np.array(boxes, float), np.array(scores, float)
    order = np.argsort(-score, kind="stable")
    xyxy, score = xyxy[order], score[order]
    keep = split_merged(xyxy, score, nms(xyxy, iou, 100), iou, DEFAULT_SPLIT)
    return xyxy[keep].tolist()


def test_plain_nms_keeps_only_the_union_and_the_split_gives_both() -> None:
    xyxy = np.array([UNION, LEFT, RIGHT], float)
    assert nms(xyxy, 0.45, 100).tolist() == [0]  # the problem: each part overlaps the union at IoU > 0.45
    assert run([UNION, LEFT, RIGHT], [0.86, 0.83, 0.76]) == [LEFT, RIGHT]


def test_no_split_for_one_ugv_and_its_weak_part_boxes() -> None:
    # a UGV's own halves score far below its whole box
    assert run([UNION, LEFT, RIGHT], [0.86, 0.40, 0.35]) == [UNION]
    # one part alone is no pair
    assert run([UNION, LEFT], [0.86, 0.83]) == [UNION]
    # two near-copies of one part are not two UGVs
    assert run([UNION, LEFT, [174, 205, 262, 244]], [0.86, 0.83, 0.80]) == [UNION]
    # parts that do not cover the box between them
    assert run([[150, 204, 320, 245], LEFT, RIGHT], [0.86, 0.83, 0.76]) == [[150, 204, 320, 245]]


def test_a_part_another_kept_box_stands_for_is_no_new_ugv() -> None:
    far = [400, 300, 500, 360]
    assert run([UNION, LEFT, RIGHT, far], [0.86, 0.83, 0.76, 0.9]) == [far, LEFT, RIGHT]
    # an equally confident box kept beside the union already covers the left part: keep the union
    left_kept = [140, 204, 232, 245]
    assert run([UNION, LEFT, RIGHT, left_kept], [0.86, 0.83, 0.76, 0.85]) == [UNION, left_kept]


def test_nms_postprocess_splits_only_when_asked() -> None:
    def cxcywh(b: list[float], s: float) -> list[float]:
        return [(b[0] + b[2]) / 2, (b[1] + b[3]) / 2, b[2] - b[0], b[3] - b[1], s, 1.0]  # one class

    pred = np.array([[cxcywh(UNION, 0.86), cxcywh(LEFT, 0.83), cxcywh(RIGHT, 0.76)]], np.float32)
    assert len(nms_postprocess(pred, 0.25, 0.45)[0]) == 1
    out = nms_postprocess(pred, 0.25, 0.45, split=DEFAULT_SPLIT)[0]
    np.testing.assert_allclose(out[:, :4], [LEFT, RIGHT], atol=1e-3)
    np.testing.assert_allclose(out[:, 4], [0.83, 0.76], atol=1e-6)


def test_the_service_setting_turns_the_split_off() -> None:
    from services.detector.main import load_model
    from services.detector.settings import DetectorSettings
    from services.runtime.settings import build_settings

    on, _ = load_model(build_settings(DetectorSettings, "detector", {}))
    off, _ = load_model(build_settings(DetectorSettings, "detector", {"split_merged": False}))
    assert getattr(on, "split", None) == DEFAULT_SPLIT and off is not None and getattr(off, "split", 0) is None


def test_parts_overlapping_more_than_the_nms_threshold_split_only_when_asked() -> None:
    # Two UGVs 2.8 m away, the far one half behind the near one: its parts overlap each other at IoU 0.47.
    union, near, far = [164, 329, 481, 493], [164, 331, 406, 484], [254, 327, 483, 485]
    assert run([union, near, far], [0.99, 0.88, 0.80]) == [union]  # distinct means below the NMS threshold
    xyxy, score = np.array([union, near, far], float), np.array([0.99, 0.88, 0.80])
    looser = replace(DEFAULT_SPLIT, distinct_iou=0.6)
    assert split_merged(xyxy, score, nms(xyxy, 0.45, 100), 0.45, looser).tolist() == [1, 2]
