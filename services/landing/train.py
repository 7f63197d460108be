"""`uavugv train landing`: PadNet on a generated landing dataset.

Loss = BCE(visibility) + `box_weight` * L1(offset x, offset y, size) on frames where the pad is visible.
Augmentations keep labels consistent: a horizontal flip negates offset_x, a vertical flip negates offset_y, a
transpose swaps them (the pad layout is symmetric enough that all eight orientations are real views); brightness
gain for lighting. Checkpoint: weights + model config + train config + metrics (best epoch by validation F1, then
offset error); an ONNX export next to it.
"""

from __future__ import annotations

import argparse
import json
import logging
import random
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from services.common.checkpoint import load_checkpoint, save_checkpoint
from services.common.metrics import binary_metrics
from services.landing.data import LandingSet, load_landing
from services.landing.model import PRESETS, PadNet, PadNetConfig, n_params, preprocess

log = logging.getLogger("landing.train")
KIND = "landing"


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 30
    batch: int = 32
    lr: float = 2e-3
    weight_decay: float = 1e-4
    seed: int = 0
    preset: str = "padnet"
    box_weight: float = 5.0
    brightness: float = 0.3
    threads: int = 1
    init: str = ""  # start from this checkpoint's weights (fine-tuning) instead of a fresh initialisation


def stack(ds: LandingSet, cfg: PadNetConfig) -> torch.Tensor:
    x = np.stack([preprocess(im, cfg) for im in ds.images]) if len(ds) else np.zeros((0, cfg.input, cfg.input))
    return torch.from_numpy(x.astype(np.float32)).unsqueeze(1)  # (N, 1, input, input)


def augment(x: torch.Tensor, t: torch.Tensor, tc: TrainConfig, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    t = t.clone()
    n = x.shape[0]
    hf, vf, tr = (torch.rand(n, generator=g) < 0.5 for _ in range(3))
    x = torch.where(hf[:, None, None, None], x.flip(-1), x)
    t[:, 0] = torch.where(hf, -t[:, 0], t[:, 0])
    x = torch.where(vf[:, None, None, None], x.flip(-2), x)
    t[:, 1] = torch.where(vf, -t[:, 1], t[:, 1])
    x = torch.where(tr[:, None, None, None], x.transpose(-1, -2), x)
    t[:, [0, 1]] = torch.where(tr[:, None], t[:, [1, 0]], t[:, [0, 1]])
    if tc.brightness > 0:
        gain = 1.0 + (torch.rand(n, 1, 1, 1, generator=g) * 2 - 1) * tc.brightness
        x = (x * gain).clamp(0.0, 1.0)
    return x, t


def loss_fn(out: torch.Tensor, vis: torch.Tensor, target: torch.Tensor, box_weight: float) -> torch.Tensor:
    bce = F.binary_cross_entropy_with_logits(out[:, 0], vis)
    l1 = (out[:, 1:] - target).abs().sum(1)
    box = (l1 * vis).sum() / vis.sum().clamp(min=1.0)
    return bce + box_weight * box


@torch.no_grad()
def predict(model: PadNet, x: torch.Tensor, batch: int = 256) -> np.ndarray:
    """-> (N, 4): visibility probability, offset x, offset y, size."""
    model.eval()
    outs = [model(x[i : i + batch]) for i in range(0, len(x), batch)]
    if not outs:
        return np.zeros((0, 4), np.float32)
    out = torch.cat(outs)
    out[:, 0] = torch.sigmoid(out[:, 0])
    return out.numpy()


def landing_metrics(
    pred_vis: np.ndarray, pred_box: np.ndarray, vis: np.ndarray, target: np.ndarray, threshold: float = 0.5
) -> dict[str, float]:
    """Detection metrics, plus offset/size errors over true positives (normalised units; x image width/2 = px)."""
    m = binary_metrics(vis > 0.5, pred_vis, threshold)
    tp = (vis > 0.5) & (pred_vis >= threshold)
    if tp.any():
        err = np.hypot(pred_box[tp, 0] - target[tp, 0], pred_box[tp, 1] - target[tp, 1])
        m["offset_error"] = float(err.mean())
        m["offset_error_p95"] = float(np.percentile(err, 95))
        m["size_error"] = float(np.abs(pred_box[tp, 2] - target[tp, 2]).mean())
    else:
        m["offset_error"] = m["offset_error_p95"] = m["size_error"] = float("nan")
    return m


def seed_all(seed: int) -> torch.Generator:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def train(
    train_set: LandingSet, val_set: LandingSet, tc: TrainConfig, out: Path, cfg: PadNetConfig | None = None
) -> dict[str, float]:
    torch.set_num_threads(tc.threads)
    g = seed_all(tc.seed)
    cfg = cfg or PRESETS[tc.preset]
    model = PadNet(cfg)
    if tc.init:
        model.load_state_dict(load_checkpoint(tc.init, KIND)["state_dict"])
    opt = torch.optim.AdamW(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=tc.lr, total_steps=max(1, tc.epochs) * max(1, -(-len(train_set) // tc.batch))
    )
    x_all, v_all, t_all = stack(train_set, cfg), torch.from_numpy(train_set.visible), torch.from_numpy(train_set.target)
    x_val = stack(val_set, cfg)
    log.info("PadNet %s: %d params; %d train / %d val frames", tc.preset, n_params(model), len(train_set), len(val_set))
    best: dict[str, float] = {}
    best_key = (-1.0, 0.0)
    history = []
    for epoch in range(tc.epochs):
        t0 = time.perf_counter()
        model.train()
        perm = torch.randperm(len(train_set), generator=g)
        total = 0.0
        for i in range(0, len(perm), tc.batch):
            idx = perm[i : i + tc.batch]
            x, t = augment(x_all[idx], t_all[idx], tc, g)
            loss = loss_fn(model(x), v_all[idx], t, tc.box_weight)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
        p = predict(model, x_val)
        vm = landing_metrics(p[:, 0], p[:, 1:], val_set.visible, val_set.target)
        row = {
            "epoch": epoch,
            "loss": total / max(1, len(train_set)),
            "seconds": time.perf_counter() - t0,
            **{f"val_{k}": vm[k] for k in ("precision", "recall", "f1", "offset_error", "size_error")},
        }
        history.append(row)
        log.info(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
        key = (vm["f1"], -(vm["offset_error"] if vm["offset_error"] == vm["offset_error"] else 9.0))
        if key >= best_key:
            best_key, best = key, dict(row)
            save_checkpoint(
                out / "checkpoint.pt",
                KIND,
                model.state_dict(),
                cfg.to_dict(),
                asdict(tc),
                {"best": best, "history": history},
            )
    (out / "history.json").write_text(json.dumps(history, indent=1))
    return best


def export_onnx(checkpoint: Path, path: Path) -> Path:
    from services.landing.infer import load_model

    model = load_model(checkpoint)
    x = torch.zeros(1, 1, model.cfg.input, model.cfg.input)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (x,),
            str(path),
            input_names=["image"],
            output_names=["out"],
            dynamic_axes={"image": {0: "batch"}},
            dynamo=False,
        )
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv train landing", description=__doc__.split("\n")[0])
    p.add_argument(
        "--data",
        required=True,
        help="dataset dir from `uavugv dataset generate --task landing` (DIR1,DIR2 joins several)",
    )
    p.add_argument("--out", required=True, help="run dir: checkpoint.pt, model.onnx, history.json, metrics.json")
    d = TrainConfig()
    for f, v in asdict(d).items():
        if f != "preset":
            p.add_argument("--" + f.replace("_", "-"), type=type(v), default=v, help=f"default: {v}")
    p.add_argument("--preset", choices=sorted(PRESETS), default=d.preset)
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(message)s")
    tc = TrainConfig(**{f: getattr(args, f) for f in asdict(d)})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    best = train(load_landing(args.data, "train"), load_landing(args.data, "val"), tc, out)
    export_onnx(out / "checkpoint.pt", out / "model.onnx")
    (out / "metrics.json").write_text(json.dumps(best, indent=1))
    print(json.dumps({"out": str(out), **best}))
    return 0
