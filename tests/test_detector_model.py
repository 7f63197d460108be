"""YOLOv5 model: layer shapes per scale, seeded determinism, training writes self-contained checkpoints."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from detector_synth import make_dataset, one_torch_thread  # noqa: F401

from services.detector.infer import load_checkpoint
from services.detector.model import YOLO, config_for, count_params
from services.detector.train import TrainConfig, Trainer
from services.detector.train import main as train_main


@pytest.mark.parametrize("scale", ["tiny", "n", "s"])
def test_shapes_every_scale(scale: str) -> None:
    torch.manual_seed(0)
    model = YOLO(config_for(scale))
    x = torch.rand(2, 1, 64, 96)
    model.train()
    maps = model(x)
    assert isinstance(maps, list)
    assert [tuple(m.shape) for m in maps] == [(2, 3, 8, 12, 6), (2, 3, 4, 6, 6), (2, 3, 2, 3, 6)]
    model.eval()
    with torch.no_grad():
        out = model(x)
    assert isinstance(out, torch.Tensor)
    assert out.shape == (2, 3 * (8 * 12 + 4 * 6 + 2 * 3), 6)
    assert bool(((out[..., 4:] >= 0) & (out[..., 4:] <= 1)).all())


def test_upstream_sizes_and_classes() -> None:
    # YOLOv5n/s have 1.9 M / 7.2 M parameters with 3 input channels and 80 classes (upstream's table).
    assert abs(count_params(YOLO(config_for("n"))) - 1.76e6) < 0.05e6
    assert abs(count_params(YOLO(config_for("s"))) - 7.02e6) < 0.1e6
    m = YOLO(config_for("tiny", nc=3))
    m.train()
    assert m(torch.rand(1, 1, 64, 64))[0].shape[-1] == 8


def _fit(data: Path, out: Path, epochs: int = 1, **kw: object) -> list[dict[str, float]]:
    cfg = TrainConfig(
        data=str(data),
        out=str(out),
        scale="tiny",
        imgsz=64,
        epochs=epochs,
        batch=4,
        workers=0,
        warmup_iters=2,
        nbs=4,
        limit=8,
        **kw,
    )  # type: ignore[arg-type]
    return Trainer(cfg).fit()


def test_seeded_training_is_deterministic(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d", n_train=8, n_val=2, size=64)
    a = _fit(data, tmp_path / "a")
    b = _fit(data, tmp_path / "b")
    assert a[0]["box"] == b[0]["box"] and a[0]["obj"] == b[0]["obj"]
    wa = torch.load(tmp_path / "a" / "last.pt", weights_only=True)["state_dict"]
    wb = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    c = _fit(data, tmp_path / "c", seed=1)
    assert c[0]["box"] != a[0]["box"]


def test_checkpoint_round_trip_and_resume(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d", n_train=8, n_val=2, size=64)
    run = tmp_path / "run"
    assert (
        train_main(
            [
                "--data",
                str(data),
                "--out",
                str(run),
                "--scale",
                "tiny",
                "--imgsz",
                "64",
                "--epochs",
                "1",
                "--batch",
                "4",
                "--workers",
                "0",
                "--limit",
                "8",
            ]
        )
        == 0
    )
    for name in ("best.pt", "last.pt", "results.csv", "results.png"):
        assert (run / name).exists(), name
    model, ckpt = load_checkpoint(run / "best.pt")  # rebuilt from the file alone
    assert ckpt["train_config"]["imgsz"] == 64 and ckpt["model_config"]["width_multiple"] == 0.0625
    assert "map50" in ckpt["metrics"]
    last = torch.load(run / "last.pt", weights_only=True)
    ref = YOLO(config_for("tiny"))
    ref.load_state_dict(last["state_dict"])
    x = torch.rand(1, 1, 64, 64)
    with torch.no_grad():
        assert torch.allclose(model(x), ref.eval()(x))
    assert train_main(["--data", str(data), "--out", str(run), "--resume", "--epochs", "2"]) == 0
    resumed = torch.load(run / "last.pt", weights_only=True)
    assert resumed["epoch"] == 1 and len(resumed["history"]) == 2
    assert (run / "results.csv").read_text().count("\n") == 3
