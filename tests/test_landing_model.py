"""Landing: PadNet shapes/determinism/overfit/checkpoint round trip, the classical detector, eval output."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from services.landing import evaluate as ev
from services.landing import train as tr
from services.landing.classical import ClassicalDetector
from services.landing.data import load_landing
from services.landing.infer import ClassicalEstimator, LearnedDetector, load_model
from services.landing.model import PRESETS, PadNet
from services.sim.textures import pattern_texture

torch.set_num_threads(1)


def paste(img: np.ndarray, pattern: str, cx: float, cy: float, side: float, angle: float) -> None:
    tex = pattern_texture(pattern).astype(np.float32)
    t = tex.shape[0]
    m = cv2.getRotationMatrix2D((t / 2, t / 2), angle, side / t)
    m[:, 2] += (cx - t / 2, cy - t / 2)
    h, w = img.shape
    warped = cv2.warpAffine(tex, m, (w, h), flags=cv2.INTER_AREA)
    mask = cv2.warpAffine(np.ones_like(tex), m, (w, h), flags=cv2.INTER_AREA)
    img[:] = np.clip(img * (1 - mask) + warped, 0, 255).astype(np.uint8)


def scene(rng: np.random.Generator, kind: str, size: int = 160) -> tuple[np.ndarray, dict[str, float]]:
    img = np.clip(rng.normal(150, 12, (size, size)), 0, 255).astype(np.uint8)
    lab = {"pad_visible": 0, "offset_x": 0.0, "offset_y": 0.0, "size": 0.0}
    side = float(rng.uniform(30, 60))
    cx, cy = (float(v) for v in rng.uniform(side, size - side, 2))
    if kind == "pad":
        cv2.rectangle(img, (int(cx - side), int(cy - side * 0.8)), (int(cx + side), int(cy + side * 0.8)), 200, -1)
        paste(img, "pad", cx, cy, side, float(rng.uniform(0, 360)))
        lab = {
            "pad_visible": 1,
            "offset_x": (cx - size / 2) / (size / 2),
            "offset_y": (cy - size / 2) / (size / 2),
            "size": side / size,
        }
    elif kind != "empty":
        paste(img, kind, cx, cy, side, float(rng.uniform(0, 360)))
    return img, lab


def make_dataset(root: Path, n: int = 40, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True)
    kinds = ("pad", "pad", "empty", "decoy_ring", "decoy_checker")
    rows = []
    for i in range(n):
        img, lab = scene(rng, kinds[i % len(kinds)])
        name = f"images/{i:04d}.png"
        cv2.imwrite(str(root / name), img)
        rows.append(
            {"frame": i, "split": "train" if i < 30 else "val", "image": name, **lab, "kind": kinds[i % len(kinds)]}
        )
    with (root / "frames.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return root


def test_padnet_shapes_and_ranges() -> None:
    for name in ("padnet", "tiny"):
        cfg = PRESETS[name]
        out = PadNet(cfg).eval()(torch.rand(3, 1, cfg.input, cfg.input))
        assert out.shape == (3, 4)
        assert out[:, 1:3].abs().max() <= 1 and ((out[:, 3] >= 0) & (out[:, 3] <= 1)).all()


def test_flip_augmentation_moves_labels_with_the_image() -> None:
    x = torch.zeros(1, 1, 8, 8)
    x[0, 0, 1, 6] = 1.0  # a bright pixel up and right: offset (+, -)
    t = torch.tensor([[0.6, -0.7, 0.2]])
    tc = tr.TrainConfig(brightness=0.0)
    for seed in range(8):
        xa, ta = tr.augment(x, t, tc, torch.Generator().manual_seed(seed))
        r, c = (int(v) for v in torch.nonzero(xa[0, 0])[0])
        assert math.copysign(1, c - 3.5) == math.copysign(1, float(ta[0, 0]))
        assert math.copysign(1, r - 3.5) == math.copysign(1, float(ta[0, 1]))


def test_classical_finds_the_pad_and_refuses_decoys() -> None:
    rng = np.random.default_rng(1)
    det = ClassicalDetector(threshold=0.5)
    for i in range(6):
        img, lab = scene(rng, "pad")
        d = det.detect(img)
        assert d.visible, f"pad {i} missed (score {d.score:.2f})"
        assert abs((d.cx - 80) / 80 - lab["offset_x"]) < 0.05 and abs(d.width_px / 160 - lab["size"]) < 0.05
    for kind in ("decoy_ring", "decoy_checker", "decoy_cross", "empty"):
        img, _ = scene(rng, kind)
        assert not det.detect(img).visible, kind


def _train(out: Path, data: Path, seed: int, epochs: int = 3) -> dict[str, float]:
    tc = tr.TrainConfig(epochs=epochs, batch=8, seed=seed, preset="tiny")
    return tr.train(load_landing(data, "train"), load_landing(data, "val"), tc, out, PRESETS["tiny"])


def test_seeded_training_is_deterministic(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d")
    a, b = _train(tmp_path / "a", data, 4), _train(tmp_path / "b", data, 4)
    assert a["loss"] == b["loss"]
    wa = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)["state_dict"]
    wb = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_fine_tuning_starts_from_the_given_checkpoint(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d")
    _train(tmp_path / "a", data, 4)
    base = tmp_path / "a" / "checkpoint.pt"
    tc = tr.TrainConfig(epochs=1, batch=8, seed=9, preset="tiny", lr=0.0, init=str(base))
    tr.train(load_landing(data, "train"), load_landing(data, "val"), tc, tmp_path / "b", PRESETS["tiny"])
    wa = torch.load(base, weights_only=True)["state_dict"]
    wb = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)["state_dict"]
    params = [name for name, _ in PadNet(PRESETS["tiny"]).named_parameters()]  # BN statistics move even at lr 0
    assert params and all(torch.equal(wa[k], wb[k]) for k in params)


def test_one_batch_overfits() -> None:
    torch.manual_seed(0)
    model = PadNet(PRESETS["tiny"])
    x = torch.rand(8, 1, 32, 32)
    vis = torch.tensor([1, 0] * 4, dtype=torch.float32)
    target = torch.rand(8, 3) * 0.5
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(200):
        model.train()
        loss = tr.loss_fn(model(x), vis, target, 1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 0.1


def test_checkpoint_round_trip_onnx_and_eval(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = make_dataset(tmp_path / "d")
    _train(tmp_path / "run", data, 0, epochs=2)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    blob = torch.load(ckpt, weights_only=True)
    assert blob["model_config"]["input"] == 32 and blob["train_config"]["preset"] == "tiny"
    img = cv2.imread(str(data / "images" / "0000.png"), cv2.IMREAD_GRAYSCALE)
    torch_raw = LearnedDetector(ckpt, "torch").raw(img)
    tr.export_onnx(ckpt, tmp_path / "run" / "model.onnx")
    onnx_det = LearnedDetector(ckpt, "onnx")
    assert onnx_det._session is not None
    assert np.allclose(torch_raw, onnx_det.raw(img), atol=1e-4)
    assert load_model(ckpt).cfg == PRESETS["tiny"]
    assert ev.eval_main(["--data", str(data), "--weights", str(ckpt), "--method", "both", "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert [x["method"] for x in lines] == ["learned", "classical"]
    assert {"precision", "recall", "offset_error", "per_kind"} <= set(lines[0])
    assert lines[1]["precision"] == 1.0  # the classical detector on clean synthetic pads and decoys
    assert isinstance(ClassicalEstimator().estimate(img).visible, bool)


def test_several_datasets_join_split_by_split(tmp_path: Path) -> None:
    a, b = make_dataset(tmp_path / "a", n=40, seed=1), make_dataset(tmp_path / "b", n=35, seed=2)
    joined = load_landing(f"{a},{b}", "train")
    one, two = load_landing(a, "train"), load_landing(b, "train")
    assert len(joined) == len(one) + len(two) == 60
    assert np.array_equal(joined.target, np.concatenate([one.target, two.target]))
    assert joined.names[0].startswith(str(a)) and joined.names[-1].startswith(str(b))
    with pytest.raises(FileNotFoundError):
        load_landing(f"{a},{tmp_path / 'missing'}")
