"""Heading features, network, training, checkpoint, baseline and evaluation, on the fast box-only fixture."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.heading.baseline import Camera, baseline_heading_deg
from services.heading.features import Normaliser, box_features
from services.heading.model import PRESETS, ModelConfig, Predictor, TrainConfig
from services.heading.synth import box_of, generate, ugv_corners, write
from services.heading.tracker import iou_matrix
from services.heading.train import fit

ROOT = Path(__file__).resolve().parents[1]


def test_paper_features_by_hand() -> None:
    # Box (100, 200)-(300, 300) in a 640x640 image: cx = 400/1280, cy = 500/1280, A = 200*100/640², α = h/w.
    f = box_features(np.array([[100.0, 200.0, 300.0, 300.0]]), 640, 640, "paper")
    assert f.shape == (1, 4)
    np.testing.assert_allclose(f[0], [0.3125, 0.390625, 20000 / 409600, 0.5], rtol=1e-6)


def test_box_features_by_hand_non_square() -> None:
    f = box_features(np.array([[64.0, 48.0, 128.0, 144.0]]), 640, 480, "box")
    # cx, cy, A, α, x1, y1, x2, y2, w, h — x over the width, y over the height
    expected = [96 / 640, 96 / 480, 64 * 96 / (640 * 480), 96 / 64, 0.1, 0.1, 0.2, 0.3, 0.1, 0.2]
    np.testing.assert_allclose(f[0], expected, rtol=1e-6)


def test_geo_features_need_a_camera() -> None:
    with pytest.raises(ValueError, match="intrinsics"):
        box_features(np.array([[1.0, 2.0, 3.0, 4.0]]), 640, 640, "geo")
    cam = Camera.from_fov(640, 640)
    f = box_features(np.array([[300.0, 300.0, 340.0, 340.0]]), 640, 640, "geo", cam)
    assert f.shape == (1, 16) and abs(f[0, 10]) < 1e-6 and abs(f[0, 11]) < 1e-6  # centred: zero bearing


def test_camera_projection_and_bearing_agree() -> None:
    cam = Camera.from_fov(640, 640, 60.0, 20.0, 1.5, mount_x_m=0.0)
    for bearing in (-25.0, 0.0, 12.0):
        p = np.array([[5 * math.cos(math.radians(bearing)), 5 * math.sin(math.radians(bearing)), 0.2]])
        u, v = cam.project(p)[0]
        assert (u < 320) == (bearing > 0) or bearing == 0  # REP-103: left of centre is positive
        assert cam.ground_bearing_deg(np.array([u]), np.array([v]))[0] == pytest.approx(bearing, abs=1e-6)


def test_baseline_error_is_small_far_and_larger_near() -> None:
    cam = Camera.from_fov(640, 640)
    far = box_of(cam, ugv_corners(8.0, 1.0, 0.7))
    near = box_of(cam, ugv_corners(1.8, 0.3, 0.7))
    assert far is not None and near is not None
    truth_far, truth_near = math.degrees(math.atan2(1.0, 8.0)), math.degrees(math.atan2(0.3, 1.8))
    err_far = abs(baseline_heading_deg(np.array(far), cam)[0] - truth_far)
    err_near = abs(baseline_heading_deg(np.array(near), cam)[0] - truth_near)
    assert err_far < 0.5 and err_near > err_far


def test_paper_preset_is_the_paper() -> None:
    p = PRESETS["paper"]
    assert (p.model.features, p.model.hidden, p.model.standardise) == ("paper", (64, 32), False)
    assert (p.train.epochs, p.train.lr, p.train.batch, p.train.schedule) == (100, 1e-3, 32, "constant")


def _xy(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rows = generate(n, seed)
    xyxy = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in rows], float)
    y = np.array([r["rel_heading_deg"] for r in rows], float)
    return box_features(xyxy, 640, 640, "paper"), y


def test_ann_overfits_a_small_set() -> None:
    x, y = _xy(32, 1)
    pred = fit(x, y, ModelConfig("paper", (64, 32), True), TrainConfig(epochs=400, lr=3e-3, batch=32))
    err = np.abs(pred.predict(x)[0] - y)
    assert y.std() > 5.0 and err.mean() < 0.1 * y.std()


def test_seeded_training_is_deterministic_and_members_are_independent() -> None:
    x, y = _xy(200, 2)
    cfg, tc = ModelConfig("paper", (16,), True), TrainConfig(epochs=3, seed=7)
    a, b = fit(x, y, cfg, tc), fit(x, y, cfg, tc)
    np.testing.assert_array_equal(a.predict(x)[0], b.predict(x)[0])
    c = fit(x, y, cfg, TrainConfig(epochs=3, seed=8))
    assert not np.allclose(a.predict(x)[0], c.predict(x)[0])
    # Member k of a batched run with seeds [7, 8] follows the same init and batch order as a lone run of seed 7/8.
    both = fit(x, y, cfg, tc, seeds=[7, 8])
    np.testing.assert_allclose(both.member(0).predict(x)[0], a.predict(x)[0], atol=1e-3)
    np.testing.assert_allclose(both.member(1).predict(x)[0], c.predict(x)[0], atol=1e-3)


def test_checkpoint_round_trip(tmp_path: Path) -> None:
    x, y = _xy(64, 3)
    pred = fit(x, y, ModelConfig("paper", (8, 4), True), TrainConfig(epochs=2), members=3)
    pred.metrics = {"test": {"mae_deg": 1.0}}
    path = pred.save(tmp_path / "h.json")
    back = Predictor.load(path)
    assert back.members == 3 and back.model == pred.model and back.metrics == pred.metrics
    np.testing.assert_allclose(back.predict(x)[0], pred.predict(x)[0], rtol=1e-6)
    assert (back.predict(x)[1] > 0).all()  # three members disagree a little: an uncertainty


def test_normaliser_round_trip() -> None:
    x = np.array([[1.0, 10.0], [3.0, 30.0]], np.float32)
    n = Normaliser.fit(x, np.array([-5.0, 5.0]))
    np.testing.assert_allclose(n.x(x).mean(axis=0), 0, atol=1e-6)
    assert Normaliser.from_dict(n.to_dict()).y_inverse(n.y(np.array([2.0])))[0] == pytest.approx(2.0)


def _cli(*args: str) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "services.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=120, check=True
    )
    return out.stdout


def test_train_then_eval_prints_every_key(tmp_path: Path) -> None:
    cam = Camera.from_fov(640, 640)
    rows = generate(300, 4, cam)
    inside = next(r for r in rows if float(r["x1"]) > 5 and float(r["x2"]) < 630 and float(r["y2"]) < 630)
    inside["occluded"] = 1  # one occluded row: left out, counted
    data = write(tmp_path / "data", rows, cam, 60.0)
    _cli("train", "heading", "--data", str(data), "--out", str(tmp_path / "run"), "--preset", "tiny")
    out = _cli(
        "eval",
        "heading",
        "--data",
        str(data),
        "--weights",
        str(tmp_path / "run" / "heading.json"),
        "--split",
        "all",
        "--json",
        "--plots",
        str(tmp_path / "plots"),
        "--worst",
        "3",
        "--predictions",
        str(tmp_path / "pred.csv"),
    )
    report = json.loads(out)
    entry = report["all"]
    worst = entry["worst"]
    assert len(worst) == 3 and abs(worst[0]["error_deg"]) == pytest.approx(entry["max_abs_deg"], abs=1e-4)
    assert abs(worst[0]["error_deg"]) >= abs(worst[1]["error_deg"]) >= abs(worst[2]["error_deg"])
    assert worst[0]["iou"] == 1.0 and worst[0]["box"] == worst[0]["true_box"]  # truth boxes
    for key in ("mse_deg2", "mae_deg", "rmse_deg", "max_abs_deg", "n", "occluded", "cut_off", "missed"):
        assert key in entry, key
    for key in ("mse_deg2", "mae_deg", "rmse_deg", "max_abs_deg", "n"):
        assert key in entry["baseline"], key
    assert entry["occluded"] == 1 and entry["missed"] == 0
    groups = entry["groups"]
    assert set(groups) >= {"overlap", "border", "plain"} and groups["plain"]["n"] <= entry["n"]
    assert max(g["max_abs_deg"] for g in groups.values() if g["n"]) == pytest.approx(entry["max_abs_deg"])
    assert entry["n"] == 300 - 1 - entry["cut_off"] and entry["baseline"]["n"] == entry["n"]
    assert entry["rmse_deg"] == pytest.approx(math.sqrt(entry["mse_deg2"]))
    assert all(Path(p).stat().st_size > 1000 for p in report["plots"])
    over = entry["over_deg"]
    assert over["0.25"] >= over["0.5"] >= over["1.0"] and (over["0.5"] > 0) == (entry["max_abs_deg"] > 0.5)
    with open(report["predictions"]) as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == entry["n"] and {ln["split"] for ln in lines} == {"all"}
    err = np.array([float(ln["error_deg"]) for ln in lines])
    assert np.abs(err).max() == pytest.approx(entry["max_abs_deg"], abs=1e-5)
    assert np.abs(err).mean() == pytest.approx(entry["mae_deg"], abs=1e-6)
    assert entry["p99_abs_deg"] == pytest.approx(np.percentile(np.abs(err), 99), abs=1e-5)
    assert over["0.25"] == int((np.abs(err) > 0.25).sum())


def test_shipped_weights_load_and_are_small() -> None:
    path = ROOT / "services" / "heading" / "weights" / "heading.json"
    if not path.exists():
        pytest.skip("no shipped weights yet")
    pred = Predictor.load(path)
    assert path.stat().st_size < 2_000_000
    assert pred.predict(
        box_features(np.array([[300.0, 300.0, 340.0, 330.0]]), 640, 640, pred.model.features, Camera.from_fov(640, 640))
    )[0].shape == (1,)


def test_crop_model_trains_on_rendered_fixture(tmp_path: Path) -> None:
    from services.heading import crop
    from services.heading.dataset import load_rows

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(60, 6, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    crops = crop.crops_for(rows, data, rows.xyxy, cache_dir=None)
    assert crops.shape == (60, crop.SIZE, crop.SIZE) and crops.std() > 5  # the box is drawn, not blank
    np.testing.assert_allclose(crop.mirror(crop.mirror(rows.xyxy, rows.width), rows.width), rows.xyxy)
    model = crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "box", None, epochs=2, width=8)
    pred = model.predict(crops, rows.xyxy, rows)
    assert pred.shape == (60,) and np.isfinite(pred).all()


def random_boxes(n: int, seed: int, x1: tuple, y1: tuple, width: tuple, height: tuple) -> np.ndarray:
    """(n, 4) boxes with corners and sides uniform in the given (low, high) ranges."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(*x1, n), rng.uniform(*y1, n)
    return np.stack([x, y, x + rng.uniform(*width, n), y + rng.uniform(*height, n)], axis=1)


def test_jittered_boxes_stay_in_the_image_near_the_truth_and_repeat_per_seed() -> None:
    from services.heading import crop

    truth = random_boxes(500, 0, (0, 560), (0, 600), (5, 80), (5, 40))
    size = np.full(500, 640.0)
    a = crop.jitter(truth, size, size, np.random.default_rng(3))
    np.testing.assert_array_equal(a, crop.jitter(truth, size, size, np.random.default_rng(3)))
    assert (a[:, 0] >= 0).all() and (a[:, 2] <= 642).all() and (a[:, 2] - a[:, 0] >= 2).all()
    assert (a[:, 3] - a[:, 1] >= 2).all()
    iou = np.diag(iou_matrix(truth, a))
    assert 0.6 < np.median(iou) < 0.98 and (iou < 0.8).mean() > 0.1  # moved, some widened, still the same UGV
    assert not np.allclose(a, crop.jitter(truth, size, size, np.random.default_rng(4)))


def test_shrink_cuts_boxes_short_on_one_side_and_leaves_the_old_recipe_alone() -> None:
    from services.heading import crop

    truth = random_boxes(2000, 1, (100, 400), (100, 400), (20, 80), (10, 40))  # clear of the image's edges
    size = np.full(2000, 640.0)
    old = crop.jitter(truth, size, size, np.random.default_rng(3))
    np.testing.assert_array_equal(old, crop.jitter(truth, size, size, np.random.default_rng(3), 0.0))
    cut = crop.jitter(truth, size, size, np.random.default_rng(3), 1.0)
    width = truth[:, 2] - truth[:, 0]
    ratio = lambda b: np.mean((b[:, 2] - b[:, 0]) / width)  # noqa: E731
    # every box loses up to 40 % (mean 20 %) of its width on one side, the heights stay as they were
    assert 0.15 < ratio(old) - ratio(cut) < 0.25
    np.testing.assert_array_equal(cut[:, [1, 3]], old[:, [1, 3]])
    inside = (cut[:, 0] > old[:, 0]) ^ (cut[:, 2] < old[:, 2])  # one side moved in, not both
    assert inside.mean() > 0.99


def test_pad_and_size_set_the_crop_and_travel_with_the_checkpoint(tmp_path: Path) -> None:
    from services.heading import crop
    from services.heading.dataset import load_rows

    img = np.zeros((200, 200), np.uint8)
    img[80:120, 60:140] = 255  # an 80 x 40 box
    box = np.array([60.0, 80.0, 140.0, 120.0])
    tight, wide = (crop.crop_box(img, box, pad=p).mean() / 255 for p in (0.15, 0.4))
    # the box fills (w / (w + 2 pad w + 4))^2 of the crop, give or take the resampling at its edges
    for got, p in ((tight, 0.15), (wide, 0.4)):
        assert got == pytest.approx(80 / (80 * (1 + 2 * p) + 4) * 40 / (40 * (1 + 2 * p) + 4), abs=0.03)
    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(20, 6, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    crops = crop.crops_for(rows, data, rows.xyxy, 64, cache_dir=None, pad=0.4)
    assert crops.shape == (len(rows), 64, 64)
    model = crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "box", None, epochs=1, width=8)
    model.pad, model.size = 0.4, 64
    again = crop.load_crop(crop.save_crop(model, tmp_path / "c.pt", 8, {}), None)
    assert (again.pad, again.size) == (0.4, 64) and again.session is not None  # the ONNX export takes 64 px too
    assert np.isfinite(again.predict(crops[:4], rows.xyxy[:4], rows.take(np.arange(len(rows)) < 4))).all()


def test_merged_pairs_give_the_union_box_to_the_row_that_fills_it() -> None:
    from services.heading import crop
    from services.heading.dataset import Rows

    xyxy = np.array(
        [
            [100, 300, 300, 420],  # a near UGV ...
            [250, 280, 330, 330],  # ... and a far one behind it: merged, the union goes to the near one
            [400, 300, 500, 360],  # alone in its part of the frame
            [100, 300, 300, 420],  # another frame: the same place as the first, but alone there
        ],
        float,
    )
    n = len(xyxy)
    image = np.array(["a.png", "a.png", "a.png", "b.png"])
    rows = Rows(np.arange(n), np.full(n, "train"), image, np.full(n, 640), np.full(n, 640), xyxy,
                np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), {})  # fmt: skip
    idx, union = crop.merged(rows)
    assert idx.tolist() == [0]
    np.testing.assert_allclose(union, [[100, 280, 330, 420]])
    pair = rows.take(np.array([True, True, False, False]))
    pair.xyxy[:] = [[100, 300, 200, 340], [180, 290, 280, 330]]  # two alike: the union fits neither at IoU 0.5
    assert len(crop.merged(pair)[0]) == 0


def test_hard_rows_are_the_clean_partly_hidden_ones() -> None:
    from services.heading import crop
    from services.heading.dataset import Rows

    n = 5
    occluded = np.array([False, False, True, False, False])  # the sim flagged the third: left out anyway
    cut = np.array([False, False, False, False, True])
    rows = Rows(np.arange(n), np.full(n, "train"), np.full(n, "a.png"), np.full(n, 640), np.full(n, 640),
                np.tile([10.0, 10.0, 50.0, 40.0], (n, 1)), np.zeros(n), occluded, cut,
                {"visible_frac": np.array([1.0, 0.6, 0.3, 0.79, 0.5])})  # fmt: skip
    assert crop.hard_rows(rows).tolist() == [False, True, False, True, False]
    rows.extra.clear()  # an older dataset without visible_frac: nothing is hard
    assert not crop.hard_rows(rows).any()


def test_detector_boxes_are_matched_at_iou_half_and_misses_and_extras_counted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from services.heading import detector_adapter
    from services.heading.dataset import load_rows

    cam = Camera.from_fov(640, 640)
    rows = load_rows(write(tmp_path / "d", generate(3, 9, cam), cam, 60.0))
    b = rows.xyxy
    fake = {  # image -> detections: a shifted match and a worse duplicate, a miss (IoU < 0.5), nothing
        rows.image[0]: [
            [b[0, 0] + 3, b[0, 1], b[0, 2] + 3, b[0, 3], 0.5],
            [b[0, 0] + 2, b[0, 1], b[0, 2] + 2, b[0, 3], 0.9],
        ],
        rows.image[1]: [[b[1, 0] + 0.8 * (b[1, 2] - b[1, 0]), b[1, 1], b[1, 2] + 50, b[1, 3], 0.9]],
    }
    monkeypatch.setattr(detector_adapter, "detect_images", lambda *a, **k: fake)
    xyxy, matched = detector_adapter.matched_detections(rows, tmp_path / "d", None)
    assert matched.tolist() == [True, False, False]
    np.testing.assert_allclose(xyxy[0], b[0] + [2, 0, 2, 0])
    np.testing.assert_allclose(xyxy[1:], b[1:])  # unmatched rows keep their truth box but are flagged
    extra = detector_adapter.extra_detections(rows, tmp_path / "d", None)
    # the duplicate (on the UGV); the box too far off its UGV to match it (it still touches it); nothing
    assert [extra[im] for im in rows.image] == [(1, 0), (1, 0), (0, 0)]


def test_eval_with_detector_boxes_counts_extra_detections(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from services.heading import detector_adapter
    from services.heading import eval as heading_eval
    from services.heading.dataset import load_rows

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "d", generate(40, 5, cam), cam, 60.0)
    rows = load_rows(data)
    fake = {im: [] for im in rows.image.tolist()}
    for box, im in zip(rows.xyxy, rows.image, strict=True):  # every UGV found ...
        fake[im].append([*box.tolist(), 0.9])
    fake[rows.image[0]].append([0.0, 0.0, 20.0, 20.0, 0.8])  # ... and a box on nothing in one frame
    monkeypatch.setattr(detector_adapter, "detect_images", lambda *a, **k: fake)
    x, y = _xy(64, 3)
    pred = fit(x, y, ModelConfig("paper", (8, 4), True), TrainConfig(epochs=1))
    report = heading_eval.evaluate(str(data), pred, ["all"], "detector")
    assert report["all"]["extra"] == report["all"]["extra_on_nothing"] == 1 and report["all"]["missed"] == 0
    assert "extra" not in heading_eval.evaluate(str(data), pred, ["all"], "truth")["all"]
    from services.heading.sets import score_sets

    sets = score_sets([data, data], pred.save(tmp_path / "h.json"), tmp_path / "sets")  # detector boxes by default
    assert sets["sets"][0]["extra"] == 1 and sets["pooled"]["extra_on_nothing"] == 2


def test_detector_boxes_with_and_without_the_second_pass(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from services.detector.infer import Detector
    from services.heading import detector_adapter

    monkeypatch.setattr(detector_adapter, "CACHE", tmp_path / "cache")
    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "d", generate(4, 21, cam), cam, 60.0, images=True)
    with (data / "frames.csv").open() as f:
        images = sorted({r["image"] for r in csv.DictReader(f)})
    first = detector_adapter.detect_images(data, images, None, second_pass=False)
    both = detector_adapter.detect_images(data, images, None)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 2  # one cache per setting, never mixed
    import cv2

    plain = Detector(refine=None)([cv2.imread(str(data / p), cv2.IMREAD_GRAYSCALE) for p in images])
    for p, d in zip(images, plain, strict=True):  # off: exactly what the live service's detector gives
        np.testing.assert_allclose(np.asarray(first[p]).reshape(-1, 5), d[:, :5], atol=1e-4)
    assert set(both) == set(first)
    # through a pair splitter: cached beside the detector's own boxes, which stay as they were
    from services.heading import pairs

    always = pairs.save_splitter(pairs.PairSplitter(pairs.build(8), width=8, threshold=0.0), tmp_path / "p.pt", {})
    split = detector_adapter.detect_images(data, images, None, second_pass=False, pairs=str(always))
    assert len(list((tmp_path / "cache").glob("*.json"))) == 3
    assert sum(len(first[p]) for p in images) > 0
    assert [len(split[p]) for p in images] == [2 * len(first[p]) for p in images]
    assert detector_adapter.detect_images(data, images, None, second_pass=False) == first
    # at a threshold no box reaches: its own cache, every box as the detector gave it
    never = detector_adapter.detect_images(data, images, None, False, str(always), pairs_threshold=1.0)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 4 and never == first
    # a set drawn again into the same folder (other labels) does not meet the old set's boxes
    (data / "frames.csv").write_text((data / "frames.csv").read_text() + "\n")
    detector_adapter.detect_images(data, images, None, second_pass=False)
    assert len(list((tmp_path / "cache").glob("*.json"))) == 5


def test_eval_defaults_to_what_the_service_runs() -> None:
    from services.heading.core import crop_path
    from services.heading.eval import SHIPPED, default_weights
    from services.heading.settings import HeadingSettings

    shipped_crop = crop_path(HeadingSettings())
    assert default_weights() == (shipped_crop if shipped_crop is not None else SHIPPED)


def test_crop_model_side_targets_train_and_round_trip(tmp_path: Path) -> None:
    from services.heading import crop
    from services.heading.dataset import load_rows

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(40, 7, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    aux = crop.aux_targets(rows)
    assert aux is not None and aux.shape == (40, 5)
    np.testing.assert_allclose(aux[:, 0] ** 2 + aux[:, 1] ** 2, 1.0)
    np.testing.assert_allclose(aux[:, 4], 1.0)  # no visible_frac column: every UGV whole
    crops = crop.crops_for(rows, data, rows.xyxy, cache_dir=None)
    model = crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "box", None, epochs=2, width=8, aux_weight=0.2)
    assert model.net.aux is not None and model.net.aux.out_features == 5
    model.edge = "fill"
    path = crop.save_crop(model, tmp_path / "m.pt", 8, {})
    again = crop.load_crop(path, None, backend="torch")
    assert again.edge == "fill"  # how crops are cut travels with the weights
    np.testing.assert_allclose(again.predict(crops, rows.xyxy, rows), model.predict(crops, rows.xyxy, rows), atol=1e-5)
    onnx = crop.load_crop(path, None, backend="onnx")  # the export holds the heading alone
    np.testing.assert_allclose(onnx.predict(crops, rows.xyxy, rows), model.predict(crops, rows.xyxy, rows), atol=1e-4)
    rows.extra.pop("ugv_yaw_deg")
    assert crop.aux_targets(rows) is None
    with pytest.raises(ValueError, match="aux-weight"):
        crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "box", None, epochs=1, width=8, aux_weight=0.2)


def test_crop_edge_fill_keeps_the_window_at_the_image_border() -> None:
    from services.heading import crop

    rng = np.random.default_rng(0)
    img = rng.integers(60, 255, (120, 160), dtype=np.uint8)
    inside = np.array([40.0, 30.0, 100.0, 70.0])
    assert np.array_equal(crop.crop_box(img, inside, edge="clip"), crop.crop_box(img, inside, edge="fill"))
    at_edge = np.array([0.0, 30.0, 60.0, 70.0])  # its padded window starts 11 px left of the image
    fill, clip = crop.crop_box(img, at_edge, edge="fill"), crop.crop_box(img, at_edge, edge="clip")
    assert fill[:, :5].max() == 0 and fill[:, 12:].min() > 0  # the border shows, the image fills the rest
    assert clip.min() > 0  # clip stretches the in-image part over the whole crop
    with pytest.raises(ValueError, match="edge"):
        crop.crop_box(img, inside, edge="wrap")
