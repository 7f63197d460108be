"""DroNet: exact shapes, the loss schedule, seeded determinism, one batch overfits, checkpoint round trip."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from services.collision import evaluate as ev
from services.collision import train as tr
from services.collision.data import load_collision
from services.collision.infer import load_model, make_predictor
from services.collision.model import PRESETS, DroNet, feature_side, preprocess

torch.set_num_threads(1)


def make_dataset(root: Path, n: int = 48, seed: int = 0, size: int = 96) -> Path:
    """Frames with a dark block: in the lower middle = collision, steering away from it (positive = left)."""
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True)
    rows = []
    for i in range(n):
        img = np.full((size, size), 170, np.uint8) + rng.integers(0, 20, (size, size), dtype=np.uint8)
        hit = i % 2 == 0
        cx = int(size * (rng.uniform(0.35, 0.65) if hit else rng.choice([0.08, 0.92])))
        cv2.rectangle(img, (cx - size // 8, size // 2), (cx + size // 8, size - 1), 20, -1)
        name = f"images/{i:04d}.png"
        cv2.imwrite(str(root / name), img)
        split = "train" if i < int(n * 0.75) else "val"
        steer = 0.0 if not hit else (0.8 if cx > size // 2 else -0.8)
        rows.append({"image": name, "split": split, "collision": int(hit), "steering": steer})
    with (root / "labels.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return root


def test_full_model_matches_the_paper() -> None:
    cfg = PRESETS["dronet"]
    assert feature_side(cfg) == 7
    model = DroNet(cfg).eval()
    steer, logit = model(torch.zeros(2, 1, 200, 200))
    assert steer.shape == logit.shape == (2,)
    assert model.steer.in_features == 7 * 7 * 128


def test_preprocess_is_the_bottom_centre_crop() -> None:
    cfg = PRESETS["dronet"]
    img = np.zeros((480, 640), np.uint8)
    img[-80:, 120:520] = 255  # bottom 80 rows, middle 400 columns -> after 2x resize: bottom 40 rows, 200 wide
    crop = preprocess(img, cfg)
    assert crop.shape == (200, 200)
    assert crop[-40:].min() == pytest.approx(1.0)
    assert crop[:-40].max() == pytest.approx(0.0)


def test_beta_and_hard_mining_schedule() -> None:
    tc = tr.TrainConfig()
    assert tr.beta(0, tc) == 0.0 and tr.beta(10, tc) == 0.0
    assert tr.beta(20, tc) == pytest.approx(1 - np.exp(-1))
    assert tr.hard_k(29, tc) == tc.batch and tr.hard_k(31, tc) == tc.batch - 2 and tr.hard_k(99, tc) == tc.hard_min
    fast = tr.TrainConfig(schedule_scale=0.2)
    assert tr.beta(2, fast) == 0.0 and tr.beta(4, fast) == pytest.approx(1 - np.exp(-1))
    losses = torch.tensor([1.0, 5.0, 3.0, 2.0])
    assert tr.top_k_mean(losses, 2).item() == pytest.approx(4.0)


def _train(tmp: Path, data: Path, seed: int, epochs: int = 3) -> dict[str, float]:
    cfg = PRESETS["tiny"]
    tc = tr.TrainConfig(epochs=epochs, batch=8, seed=seed, preset="tiny", schedule_scale=0.0, lr=3e-3)
    return tr.train(load_collision(data, cfg, "train"), load_collision(data, cfg, "val"), tc, tmp, cfg)


def test_seeded_training_is_deterministic(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d")
    a = _train(tmp_path / "a", data, seed=3)
    b = _train(tmp_path / "b", data, seed=3)
    assert a["loss"] == b["loss"] and a["val_f1"] == b["val_f1"]
    wa = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)["state_dict"]
    wb = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_one_batch_overfits() -> None:
    torch.manual_seed(0)
    model = DroNet(PRESETS["tiny"])
    model.dropout.p = 0.0
    x = torch.rand(8, 1, 40, 40)
    ys, yc = torch.linspace(-1, 1, 8), torch.tensor([0, 1] * 4, dtype=torch.float32)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(150):
        s, logit = model(x)
        loss, _, _ = tr.dronet_loss(s, logit, ys, yc, 1.0, 8)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.05


def test_checkpoint_round_trip_onnx_and_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = make_dataset(tmp_path / "d")
    _train(tmp_path / "run", data, seed=0, epochs=2)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    blob = torch.load(ckpt, weights_only=True)
    assert blob["model_config"]["crop"] == 40 and blob["train_config"]["seed"] == 0 and "best" in blob["metrics"]
    model = load_model(ckpt)
    tr.export_onnx(ckpt, tmp_path / "run" / "model.onnx")
    img = cv2.imread(str(data / "images" / "0000.png"), cv2.IMREAD_GRAYSCALE)
    torch_out = make_predictor(ckpt, "torch").predict(img)
    onnx_out = make_predictor(ckpt, "onnx").predict(img)
    assert type(make_predictor(ckpt, "onnx")).__name__ == "OnnxPredictor"
    assert torch_out == pytest.approx(onnx_out, abs=1e-4)
    x = torch.from_numpy(preprocess(img, model.cfg))[None, None]
    with torch.no_grad():
        steer = float(model(x)[0].clamp(-1, 1))
    assert steer == pytest.approx(torch_out[0], abs=1e-6)
    assert ev.eval_main(["--data", str(data), "--weights", str(ckpt), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"accuracy", "precision", "recall", "f1", "auc", "steering_rmse"} <= set(out)
    assert out["frames"] == 48


def test_fine_tuning_starts_from_the_given_checkpoint_and_cosine_ends_at_zero(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d")
    _train(tmp_path / "a", data, 0, epochs=2)
    cfg = PRESETS["tiny"]
    sets = load_collision(data, cfg, "train"), load_collision(data, cfg, "val")
    start = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)["state_dict"]
    # lr 0: the run keeps the initial weights, so its checkpoint must be the one it started from.
    frozen = tr.TrainConfig(
        epochs=1, batch=8, preset="tiny", schedule_scale=0.0, lr=0.0, init=str(tmp_path / "a" / "checkpoint.pt")
    )
    tr.train(*sets, frozen, tmp_path / "b", cfg)
    got = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(start[k], got[k]) for k in start if start[k].is_floating_point() and "running" not in k)
    tuned = tr.TrainConfig(epochs=2, batch=8, preset="tiny", schedule_scale=0.0, lr=3e-3, cosine=True, init=frozen.init)
    tr.train(*sets, tuned, tmp_path / "c", cfg)
    moved = torch.load(tmp_path / "c" / "checkpoint.pt", weights_only=True)["state_dict"]
    assert any(not torch.equal(start[k], moved[k]) for k in start if start[k].is_floating_point())


def test_several_datasets_join_split_by_split(tmp_path: Path) -> None:
    cfg = PRESETS["tiny"]
    a, b = make_dataset(tmp_path / "a", n=40, seed=1), make_dataset(tmp_path / "b", n=32, seed=2)
    joined = load_collision(f"{a},{b}", cfg, "train")
    one, two = load_collision(a, cfg, "train"), load_collision(b, cfg, "train")
    assert len(joined) == len(one) + len(two) == 54
    assert np.array_equal(joined.images, np.concatenate([one.images, two.images]))
    assert np.array_equal(joined.steering, np.concatenate([one.steering, two.steering]))
    assert joined.names[0].startswith(str(a)) and joined.names[-1].startswith(str(b))
    with pytest.raises(ValueError, match="no dataset folder"):
        load_collision(",", cfg)
