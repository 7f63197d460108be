"""The heading box refiner (services/heading/refiner.py): offsets, mirroring, training, checkpoint, service."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from services.heading import refiner as rf
from services.heading.baseline import Camera
from services.heading.crop import crops_for, mirror
from services.heading.dataset import load_rows
from services.heading.synth import generate, write


def test_offsets_round_trip_and_mirror_like_the_boxes() -> None:
    rng = np.random.default_rng(0)
    inp = np.c_[rng.uniform(0, 300, (50, 2)), rng.uniform(320, 600, (50, 2))]
    truth = inp + rng.normal(0, 8, inp.shape)
    d = rf.offsets(inp, truth)
    np.testing.assert_allclose(rf.apply(inp, d), truth, atol=1e-3)
    width = np.full(50, 640.0)
    # the offsets of the mirrored pair are the mirrored offsets: what lets training flip and inference average
    np.testing.assert_allclose(rf.offsets(mirror(inp, width), mirror(truth, width)), rf.mirror_offsets(d), atol=1e-6)
    np.testing.assert_allclose(rf.mirror_offsets(rf.mirror_offsets(d)), d)
    far = rf.offsets(inp, inp + 1e4)  # a box that far off is another UGV: clipped, not learnt from at full weight
    assert far.max() == rf.LIMIT


def _fixture(tmp_path: Path, n: int, seed: int):
    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / f"img{seed}", generate(n, seed, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    rng = np.random.default_rng(seed)
    w = rows.xyxy[:, 2] - rows.xyxy[:, 0]
    inp = rows.xyxy.copy()
    inp[:, [0, 2]] += (rng.choice([-1, 1], n) * rng.uniform(0.15, 0.3, n) * w)[:, None]  # slid sideways
    return data, rows, inp, crops_for(rows, data, inp, rf.SIZE, None, "fill", rf.PAD)


def test_refiner_learns_to_move_slid_boxes_back(tmp_path: Path) -> None:
    data, rows, inp, crops = _fixture(tmp_path, 120, 3)
    model = rf.train_refiner(crops, inp, rows.xyxy, rows.width, rows.height, epochs=40, lr=3e-3, batch=32,
                             net_width=8)  # fmt: skip
    rep = rf.box_report(inp, model.refine_crops(crops, inp, rows.width, rows.height), rows.xyxy)
    assert rep["after"]["mean_iou"] > rep["before"]["mean_iou"] + 0.05, rep
    # the same seed, the same network
    again = rf.train_refiner(crops[:40], inp[:40], rows.xyxy[:40], rows.width[:40], rows.height[:40], epochs=1,
                             net_width=8)  # fmt: skip
    twice = rf.train_refiner(crops[:40], inp[:40], rows.xyxy[:40], rows.width[:40], rows.height[:40], epochs=1,
                             net_width=8)  # fmt: skip
    a = again.refine_crops(crops[:5], inp[:5], rows.width[:5], rows.height[:5])
    np.testing.assert_array_equal(a, twice.refine_crops(crops[:5], inp[:5], rows.width[:5], rows.height[:5]))


def test_checkpoint_round_trip_onnx_agrees_and_a_crop_checkpoint_is_refused(tmp_path: Path) -> None:
    from services.heading import crop

    data, rows, inp, crops = _fixture(tmp_path, 16, 5)
    model = rf.train_refiner(crops, inp, rows.xyxy, rows.width, rows.height, epochs=1, net_width=8)
    path = rf.save_refiner(model, tmp_path / "r.pt", 8, {"note": "test"})
    onnx, torch_ = rf.load_refiner(path), rf.load_refiner(path, backend="torch")
    assert onnx.session is not None and torch_.session is None
    ref = model.refine_crops(crops, inp, rows.width, rows.height)
    for m in (onnx, torch_):
        np.testing.assert_allclose(m.refine_crops(crops, inp, rows.width, rows.height), ref, atol=1e-3)
    # the one-frame path (the service's) cuts the same crops as the dataset path
    first = rows.image == rows.image[0]
    import cv2

    img = cv2.imread(str(Path(data) / rows.image[0]), cv2.IMREAD_GRAYSCALE)
    np.testing.assert_allclose(torch_.refine(img, inp[first]), ref[first], atol=1e-4)
    assert torch_.refine(img, np.zeros((0, 4))).shape == (0, 4)
    c = crop.save_crop(crop.train_crop(crops_for(rows, data, rows.xyxy, cache_dir=None), rows.xyxy,
                                       rows.heading_deg, rows, "box", None, 1, width=8), tmp_path / "c.pt", 8, {})  # fmt: skip
    with pytest.raises(ValueError, match="not a heading box refiner"):
        rf.load_refiner(c)


def test_train_refiner_cli_then_crop_training_and_eval_read_through_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import json

    from services.heading import crop, train
    from services.heading import eval as heading_eval

    monkeypatch.setattr(crop, "CACHE", tmp_path / "cache")
    monkeypatch.setattr(rf, "CACHE", tmp_path / "cache")
    cam = Camera.from_fov(640, 640)
    data = str(write(tmp_path / "d", generate(30, 21, cam), cam, 60.0, images=True))

    def fake_detector(
        rows, data_dir, source, weights, second_pass=True
    ):  # a detector that boxes every UGV 6 px to the right
        if source == "truth":
            return rows.xyxy, np.ones(len(rows), bool)
        return rows.xyxy + np.array([6.0, 0.0, 6.0, 0.0]), np.ones(len(rows), bool)

    monkeypatch.setattr(train, "boxes_for", fake_detector)
    monkeypatch.setattr(heading_eval, "boxes_for", fake_detector)
    monkeypatch.setattr(
        heading_eval, "extra_detections", lambda rows, *a, **k: dict.fromkeys(rows.image.tolist(), (0, 0))
    )
    assert rf.main(["--data", data, "--out", str(tmp_path / "ref"), "--epochs", "1", "--width", "8"]) == 0
    report = json.loads((tmp_path / "ref" / "train.json").read_text())
    assert report["val_test_detector_boxes"]["n"] > 0 and set(report["val_test_detector_boxes"]) >= {"before", "after"}
    ref = tmp_path / "ref" / "heading_refiner.pt"
    rc = crop.main(["--data", data, "--out", str(tmp_path / "crop"), "--boxes", "truth,detector", "--features", "geo",
                    "--epochs", "1", "--width", "8", "--refiner", str(ref)])  # fmt: skip
    assert rc == 0 and json.loads((tmp_path / "crop" / "train.json").read_text())["refiner"] == str(ref)
    ckpt = tmp_path / "crop" / "heading_crop.pt"
    assert (tmp_path / "crop" / crop.REFINER_FILE).read_bytes() == ref.read_bytes()  # it travels with the model
    with_ref = heading_eval.evaluate(data, ckpt, ["all"], "detector")  # by default, the refiner the model names
    without = heading_eval.evaluate(data, ckpt, ["all"], "detector", refiner=None)
    assert with_ref["refiner"] == str(tmp_path / "crop" / crop.REFINER_FILE) and without["refiner"] is None
    assert with_ref["all"]["n"] == without["all"]["n"] and with_ref["all"]["mae_deg"] != without["all"]["mae_deg"]
    other = heading_eval.evaluate(data, ckpt, ["all"], "detector", refiner=ref)  # another one, by path
    assert other["refiner"] == str(ref) and other["all"]["mae_deg"] == pytest.approx(with_ref["all"]["mae_deg"])
    # truth boxes are never refined
    assert heading_eval.evaluate(data, ckpt, ["all"], "truth")["refiner"] is None
