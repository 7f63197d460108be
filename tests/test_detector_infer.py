"""Inference path: ONNX export agrees with PyTorch, NMS, letterbox and boxes back in source pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from detector_synth import one_torch_thread  # noqa: F401
from scipy.optimize import linear_sum_assignment

from services.common.checkpoint import save_checkpoint
from services.detector.infer import Detector, export_onnx, nms, nms_postprocess
from services.detector.model import YOLO, config_for


@pytest.fixture
def tiny_weights(tmp_path: Path) -> tuple[Path, Path]:
    torch.manual_seed(0)
    model = YOLO(config_for("tiny")).eval()
    ckpt = save_checkpoint(tmp_path / "tiny.pt", "detector", model.state_dict(), model.cfg.to_dict(), {"imgsz": 64}, {})
    onnx_path = export_onnx(model, 64, tmp_path / "tiny.onnx")
    return ckpt, onnx_path


def test_onnx_matches_pytorch(tiny_weights: tuple[Path, Path]) -> None:
    ckpt, onnx_path = tiny_weights
    # The first pass alone: the second (refine.py) is backend-independent and tested on its own.
    t, o = Detector(ckpt, backend="torch", refine=None), Detector(onnx_path, backend="onnx", threads=1, refine=None)
    assert o.imgsz == t.imgsz == 64 and o.names == ("ugv",)
    x = np.random.default_rng(0).random((3, 1, 64, 64), dtype=np.float32)  # batch of 3: the axis is dynamic
    a, b = t.forward(x), o.forward(x)
    assert a.shape == b.shape == (3, 3 * (64 + 16 + 4), 6)
    np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-3)
    # The input size is dynamic too: the shipped file runs at any multiple of 32 (the frontier in the model card).
    x96 = np.random.default_rng(2).random((1, 1, 96, 128), dtype=np.float32)
    np.testing.assert_allclose(t.forward(x96), o.forward(x96), rtol=1e-3, atol=1e-3)
    frame = (np.random.default_rng(1).random((120, 200)) * 255).astype(np.uint8)
    t.conf = o.conf = 0.0
    t.iou = o.iou = 1.0  # no suppression: near-ties in a random net must not decide the comparison
    da, db = t([frame])[0], o([frame])[0]
    assert len(da) == len(db) == 3 * (64 + 16 + 4)
    np.testing.assert_allclose(da[:20, :5], db[:20, :5], rtol=1e-3, atol=0.05)


def test_sleeping_worker_threads_give_the_same_boxes(tiny_weights: tuple[Path, Path]) -> None:
    """spin_wait=False only changes how ORT's two worker threads wait between runs, never the result."""
    spin, sleep = (Detector(tiny_weights[1], backend="onnx", threads=2, spin_wait=w) for w in (True, False))
    x = np.random.default_rng(3).random((2, 1, 64, 64), dtype=np.float32)
    np.testing.assert_array_equal(spin.forward(x), sleep.forward(x))


def test_boxes_come_back_in_source_pixels(tiny_weights: tuple[Path, Path]) -> None:
    det = Detector(tiny_weights[1], backend="onnx", threads=1, refine=None)
    # A 200x100 frame letterboxes to 64x32 + 16 px of padding on top: a box at input (10, 26)-(30, 36)
    # is source (31.25, 31.25)-(93.75, 62.5).
    raw = np.zeros((1, 1, 6), np.float32)
    raw[0, 0] = [20, 31, 20, 10, 0.9, 0]
    det.forward = lambda batch: raw  # type: ignore[method-assign]
    out = det([np.zeros((100, 200), np.uint8)])[0]
    np.testing.assert_allclose(out[0, :4], [31.25, 31.25, 93.75, 62.5], atol=1e-3)
    assert out[0, 4] == pytest.approx(0.9)


def test_nms() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 11, 11], [20, 20, 30, 30], [0, 0, 10, 9]], float)
    assert nms(boxes, 0.5, 300).tolist() == [0, 2]
    assert nms(boxes, 0.95, 300).tolist() == [0, 1, 2, 3]
    assert nms(boxes, 0.5, 1).tolist() == [0]
    pred = np.zeros((1, 4, 7), np.float32)  # two classes: overlapping boxes of different classes both stay
    pred[0, :, :4] = [[5, 5, 10, 10], [5, 5, 10, 10], [6, 5, 10, 10], [50, 50, 4, 4]]
    pred[0, :, 4] = [0.9, 0.8, 0.7, 0.1]
    pred[0, :, 5:] = [[1, 0], [0, 1], [1, 0], [1, 0]]
    out = nms_postprocess(pred, conf=0.25, iou=0.45)[0]
    assert sorted(out[:, 5].tolist()) == [0, 1] and len(out) == 2


def test_merge_nms_averages_the_kept_box_with_its_neighbours_weighted_by_score() -> None:
    pred = np.zeros((1, 4, 6), np.float32)  # one class, xywh in input px
    pred[0, :, :4] = [[20, 20, 10, 10], [22, 20, 10, 10], [20, 20, 30, 30], [60, 60, 10, 10]]
    pred[0, :, 4] = [0.9, 0.3, 0.5, 0.8]
    plain = nms_postprocess(pred, conf=0.25, iou=0.45)[0]
    merged = nms_postprocess(pred, conf=0.25, iou=0.45, merge_iou=0.5)[0]
    # Kept: boxes 0 and 3 (box 2 is suppressed by neither at IoU 0.11, so it stays too, and merges with none).
    assert len(plain) == len(merged) == 3
    np.testing.assert_array_equal(plain[:, 4], merged[:, 4])  # scores unchanged
    # Box 0 (x 15-25) and box 1 (x 17-27, IoU 0.67 with it) at weights 0.9 and 0.3: x1 = (15*0.9 + 17*0.3)/1.2.
    np.testing.assert_allclose(merged[0, :4], [15.5, 15, 25.5, 25], atol=1e-4)
    np.testing.assert_allclose(merged[1:, :4], plain[1:, :4])  # nothing near them: as NMS kept them
    pred[0, 1, 5:] = 0  # a neighbour of another class never joins the mean (two classes now)
    two = np.concatenate([pred, np.zeros((1, 4, 1), np.float32)], axis=2)
    two[0, :, 5], two[0, 1, 5:] = 1.0, [0, 1]
    out = nms_postprocess(two, conf=0.25, iou=0.45, merge_iou=0.5)[0]
    np.testing.assert_allclose(out[(out[:, 5] == 0) & (out[:, 4] > 0.85)][0, :4], [15, 15, 25, 25], atol=1e-4)


def test_flip_tta_sees_a_mirrored_frame_as_the_mirror_of_the_frame(tiny_weights: tuple[Path, Path]) -> None:
    """Both views in, pooled: the frame and its mirror give mirrored boxes (the views only swap places)."""
    # No suppression and no cap: near-ties among a random net's candidates must not decide the comparison.
    opts = {"backend": "onnx", "threads": 1, "refine": None, "split": None, "conf": 0.0, "iou": 1.0, "max_det": 999}
    det = Detector(tiny_weights[1], tta=True, **opts)  # type: ignore[arg-type]
    frame = (np.random.default_rng(4).random((64, 64)) * 255).astype(np.uint8)
    a, b = det([frame])[0], det([np.ascontiguousarray(frame[:, ::-1])])[0]
    assert len(a) == len(b) == 2 * 3 * (64 + 16 + 4)  # every candidate of both views
    mirrored = b.copy()
    mirrored[:, [0, 2]] = 64 - b[:, [2, 0]]
    cost = np.abs(a[:, None, :5] - mirrored[None, :, :5]).sum(2)  # pair the candidates up, then compare
    rows, cols = linear_sum_assignment(cost)
    np.testing.assert_allclose(a[rows, :5], mirrored[cols, :5], atol=1e-2)
    assert len(Detector(tiny_weights[1], **opts)([frame])[0]) == len(a) // 2  # type: ignore[arg-type]
