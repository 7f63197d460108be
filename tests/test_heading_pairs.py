"""The pair splitter (pairs.py): labels from geometry, the mirrored view, splitting a frame's detections."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.heading.pairs import PairSplitter, build, label_boxes, mirror_out


def test_labels_come_from_how_the_box_fits_one_ugv_or_a_pair() -> None:
    truth = np.array([[100, 100, 200, 160], [150, 102, 250, 158], [400, 300, 450, 330]], float)
    union = np.array([100, 100, 250, 160], float)
    far = np.array([500, 500, 560, 540], float)  # on nothing: a false positive, not two UGVs
    off = np.array([420, 310, 490, 350], float)  # a third on a UGV: neither clearly
    label, parts = label_boxes(np.stack([union, truth[0], truth[2], far, off]), truth)
    assert label.tolist() == [1, 0, 0, 0, -1]
    np.testing.assert_allclose(parts[0], truth[:2])  # the left UGV first
    assert not parts[1:].any()
    # a box round a pair that hides one UGV almost wholly behind the other is that one UGV's box: not two
    nested = np.array([[100, 100, 200, 160], [105, 104, 195, 158]], float)
    assert label_boxes(np.array([[100, 100, 200, 160]], float), nested)[0].tolist() == [0]
    # a pair 13 px apart, whose union fits either UGV at IoU 0.885: neither by default, two when the ceiling on
    # one UGV's fit is raised (the margin over it still keeps the nested box above one UGV's)
    deep = np.array([[0, 0, 100, 100], [13, 0, 113, 100]], float)
    assert label_boxes(np.array([[0, 0, 113, 100]], float), deep)[0].tolist() == [-1]
    assert label_boxes(np.array([[0, 0, 113, 100]], float), deep, max_single=0.95)[0].tolist() == [1]
    assert label_boxes(np.array([[100, 100, 200, 160]], float), nested, max_single=0.95)[0].tolist() == [0]
    # tune 68 frame 201's detector box: the pair's union fits it 0.08 better than the nearer UGV (0.94 against 0.86)
    close = np.array([[368, 328, 559, 477], [380, 334, 608, 487]], float)
    box = np.array([[364.46, 321.23, 608.08, 488.12]])
    assert label_boxes(box, close, max_single=0.95)[0].tolist() == [-1]
    assert label_boxes(box, close, max_single=0.95, margin=0.05)[0].tolist() == [1]
    assert label_boxes(np.array([[100, 100, 200, 160]], float), nested, 0.95, 0.05)[0].tolist() == [0]


def test_the_mirrored_view_swaps_the_parts_and_mirrors_back() -> None:
    out = np.random.default_rng(0).normal(size=(5, 9))
    np.testing.assert_allclose(mirror_out(mirror_out(out)), out)
    np.testing.assert_allclose(mirror_out(out)[:, 0], out[:, 0])  # the probability is the same either way


def test_split_replaces_a_box_by_two_only_when_the_network_says_two() -> None:
    import torch

    torch.manual_seed(0)
    img = np.random.default_rng(1).integers(0, 255, (240, 320), dtype=np.uint8)
    dets = np.array([[40, 50, 140, 110, 0.9, 0], [200, 60, 260, 100, 0.8, 0]], float)
    always, never = PairSplitter(build(8), threshold=0.0), PairSplitter(build(8), threshold=1.1)
    np.testing.assert_allclose(never.split(img, dets), dets)
    out = always.split(img, dets)
    assert out.shape == (4, 6)
    assert out[:2, 4].tolist() == [0.9, 0.9] and out[2:, 4].tolist() == [0.8, 0.8]  # each part keeps its box's score
    assert (out[:, [0, 2]] >= 0).all() and (out[:, [0, 2]] <= 320).all() and (out[:, 2] > out[:, 0]).all()
    assert always.split(img, np.zeros((0, 6))).shape == (0, 6)


def test_boxes_under_the_min_score_are_not_read() -> None:
    import torch

    torch.manual_seed(0)
    img = np.random.default_rng(1).integers(0, 255, (240, 320), dtype=np.uint8)
    dets = np.array([[40, 50, 140, 110, 0.9, 0], [200, 60, 260, 100, 0.05, 0]], float)
    out = PairSplitter(build(8), threshold=0.0).split(img, dets, min_score=0.1)
    assert out.shape == (3, 6)
    np.testing.assert_allclose(out[2], dets[1])  # the low box as it was, after the high one's two parts
    assert out[:2, 4].tolist() == [0.9, 0.9]


def test_train_heading_pairs_writes_a_splitter_and_its_threshold_curve(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from services.heading import detector_adapter
    from services.heading.baseline import Camera
    from services.heading.pairs import load_splitter
    from services.heading.pairs_train import main
    from services.heading.synth import generate, write

    monkeypatch.setattr(detector_adapter, "CACHE", tmp_path / "cache")
    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "d", generate(12, 3, cam), cam, 60.0, images=True)
    assert main(["--data", str(data), "--out", str(tmp_path / "run"), "--epochs", "1", "--width", "8"]) == 0
    summary = json.loads(capsys.readouterr().out)
    curve = summary["val_test_detector_boxes"]["by_threshold"]
    assert list(curve) == ["0.2", "0.3", "0.4", "0.5", "0.6", "0.7", "0.8"]
    assert [c["called_two"] for c in curve.values()] == sorted((c["called_two"] for c in curve.values()), reverse=True)
    assert summary["train_boxes"] > 0 and summary["width"] == 8
    model = load_splitter(tmp_path / "run" / "heading_pairs.pt")
    assert model.width == 8 and (tmp_path / "run" / "heading_pairs.onnx").exists()


def test_hard_pairs_get_more_jittered_unions_and_nothing_else_changes(tmp_path: Path) -> None:
    import cv2

    from services.heading.dataset import Rows
    from services.heading.pairs_train import samples

    # frame a (read first, so its random draws are the same either way): an easy pair, side by side, just touching
    # (union IoU 0.53 with either UGV); frame b: a hard one, one UGV half behind the other (0.67)
    boxes = {
        "a.png": [[300, 300, 380, 350], [370, 302, 450, 348]],
        "b.png": [[100, 100, 200, 160], [150, 104, 250, 156]],
    }
    for name in boxes:
        cv2.imwrite(str(tmp_path / name), np.full((480, 640), 90, np.uint8))
    image = np.array([n for n, b in boxes.items() for _ in b])
    n = len(image)
    rows = Rows(np.arange(n), np.full(n, "train"), image, np.full(n, 640), np.full(n, 480),
                np.array([b for v in boxes.values() for b in v], float), np.zeros(n), np.zeros(n, bool),
                np.zeros(n, bool))  # fmt: skip

    def twos(hard: int) -> np.ndarray:
        s = samples(rows, str(tmp_path), {}, 2, 0.0, np.random.default_rng(0), hard_copies=hard)
        return s["parts"][s["label"] == 1][:, 0, 0]  # each box of two by its left UGV's left edge

    base, more = twos(0), twos(8)
    assert (more == 300).sum() == (base == 300).sum()  # the easy pair's copies as they were
    assert (more == 100).sum() > (base == 100).sum()  # the hard pair's copies more


def test_an_ensemble_of_splitters_is_the_mean_of_their_logits_and_loads_as_one(tmp_path: Path) -> None:
    import torch

    from services.heading.pairs import load_splitter, save_splitter
    from services.heading.pairs_ensemble import main

    paths = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        paths.append(save_splitter(PairSplitter(build(8), width=8), tmp_path / f"m{seed}.pt", {}))
    members = ",".join(str(p) for p in paths)
    assert main(["--members", members, "--out", str(tmp_path / "ens")]) == 0
    crops = np.random.default_rng(2).integers(0, 255, (3, 64, 64)).astype(np.uint8)
    xyxy, size = np.array([[10, 20, 90, 70], [200, 100, 330, 180], [0, 0, 40, 30]], float), np.full(3, 640)
    logit = [
        np.log(p / (1 - p)) for p in (load_splitter(m, "torch").predict(crops, xyxy, size, size)[0] for m in paths)
    ]
    for backend in ("torch", "onnx"):
        prob, parts = load_splitter(tmp_path / "ens" / "heading_pairs.pt", backend).predict(crops, xyxy, size, size)
        np.testing.assert_allclose(prob, 1 / (1 + np.exp(-np.mean(logit, 0))), rtol=1e-4, atol=1e-6)
        assert parts.shape == (3, 2, 4)
    with pytest.raises(SystemExit, match="itself an ensemble"):
        main(["--members", f"{members},{tmp_path / 'ens' / 'heading_pairs.pt'}", "--out", str(tmp_path / "e2")])
    with pytest.raises(SystemExit, match="at least two"):
        main(["--members", str(paths[0]), "--out", str(tmp_path / "e3")])
