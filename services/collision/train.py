"""`uavugv train collision`: DroNet's loss and schedule on a generated collision dataset.

Loss = MSE(steering) + beta * BCE(collision), beta = max(0, 1 - exp(-(epoch - delay) / tau)): steering is learned
first, collision joins after `delay` epochs. Hard mining (DroNet): each term averages only the k largest
per-sample losses of the batch, k = batch size until `hard_start`, then shrinking by `hard_step` per epoch down
to `hard_min`. The paper's constants are 10/10/30 over 100 epochs; `--schedule-scale` shrinks all three together
so a CPU-sized run (tens of epochs) keeps the same shape. Checkpoint: weights + model config + train config +
metrics, the best epoch by validation F1 (ties: lower loss); an ONNX export sits next to it.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import random
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from services.collision.data import CollisionSet, load_collision
from services.collision.model import PRESETS, DroNet, DroNetConfig, n_params
from services.common.checkpoint import load_checkpoint, save_checkpoint
from services.common.metrics import binary_metrics

log = logging.getLogger("collision.train")
KIND = "collision"


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 30
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-5
    seed: int = 0
    preset: str = "dronet"
    beta_delay: float = 10.0
    beta_tau: float = 10.0
    hard_start: float = 30.0
    hard_step: int = 2
    hard_min: int = 8
    schedule_scale: float = 1.0
    flip: bool = True  # horizontal flip with steering negated: the label stays consistent
    brightness: float = 0.2  # random gain in [1 - b, 1 + b]
    threads: int = 1
    init: str = ""  # start from this checkpoint's weights (fine-tuning) instead of a fresh initialisation
    cosine: bool = False  # decay lr to 0 along a cosine over the run (DroNet keeps it constant)


def beta(epoch: int, tc: TrainConfig) -> float:
    d, t = tc.beta_delay * tc.schedule_scale, max(1e-6, tc.beta_tau * tc.schedule_scale)
    return max(0.0, 1.0 - math.exp(-(epoch - d) / t))


def hard_k(epoch: int, tc: TrainConfig) -> int:
    start = tc.hard_start * tc.schedule_scale
    if epoch < start:
        return tc.batch
    return max(tc.hard_min, tc.batch - int(round((epoch - start) * tc.hard_step)))


def top_k_mean(losses: torch.Tensor, k: int) -> torch.Tensor:
    k = min(k, losses.numel())
    return torch.topk(losses, k).values.mean()


def dronet_loss(
    steer: torch.Tensor, logit: torch.Tensor, y_steer: torch.Tensor, y_coll: torch.Tensor, b: float, k: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    mse = top_k_mean((steer - y_steer) ** 2, k)
    bce = top_k_mean(F.binary_cross_entropy_with_logits(logit, y_coll, reduction="none"), k)
    return mse + b * bce, mse, bce


def augment(x: torch.Tensor, s: torch.Tensor, tc: TrainConfig, g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    if tc.flip:
        flip = torch.rand(x.shape[0], generator=g) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        s = torch.where(flip, -s, s)
    if tc.brightness > 0:
        gain = 1.0 + (torch.rand(x.shape[0], 1, 1, 1, generator=g) * 2 - 1) * tc.brightness
        x = (x * gain).clamp(0.0, 1.0)
    return x, s


def to_tensor(images: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(images).float().div_(255.0).unsqueeze(1)  # (N, 1, crop, crop)


@torch.no_grad()
def predict(model: DroNet, images: np.ndarray, batch: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """-> steering (N,), collision probability (N,)."""
    model.eval()
    steer, prob = [], []
    for i in range(0, len(images), batch):
        s, logit = model(to_tensor(images[i : i + batch]))
        steer.append(s.clamp(-1, 1).numpy())
        prob.append(torch.sigmoid(logit).numpy())
    if not steer:
        return np.zeros(0, np.float32), np.zeros(0, np.float32)
    return np.concatenate(steer), np.concatenate(prob)


def evaluate(model: DroNet, ds: CollisionSet, threshold: float = 0.5) -> dict[str, float]:
    steer, prob = predict(model, ds.images)
    m = binary_metrics(ds.collision > 0.5, prob, threshold)
    m["steering_rmse"] = float(np.sqrt(np.mean((steer - ds.steering) ** 2))) if len(ds) else float("nan")
    return m


def seed_all(seed: int) -> torch.Generator:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    return torch.Generator().manual_seed(seed)


def train(
    train_set: CollisionSet, val_set: CollisionSet, tc: TrainConfig, out: Path, cfg: DroNetConfig | None = None
) -> dict[str, float]:
    torch.set_num_threads(tc.threads)
    g = seed_all(tc.seed)
    cfg = cfg or PRESETS[tc.preset]
    model = DroNet(cfg)
    if tc.init:
        model.load_state_dict(load_checkpoint(tc.init, KIND)["state_dict"])
    opt = torch.optim.Adam(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    steps = max(1, tc.epochs * -(-len(train_set) // tc.batch))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, (lambda i: 0.5 * (1 + math.cos(math.pi * min(i, steps) / steps))) if tc.cosine else (lambda i: 1.0)
    )
    x_all, s_all = to_tensor(train_set.images), torch.from_numpy(train_set.steering)
    c_all = torch.from_numpy(train_set.collision)
    log.info("DroNet %s: %d params; %d train / %d val frames", tc.preset, n_params(model), len(train_set), len(val_set))
    best: dict[str, float] = {}
    best_key = (-1.0, 0.0)
    history = []
    for epoch in range(tc.epochs):
        t0 = time.perf_counter()
        b, k = beta(epoch, tc), hard_k(epoch, tc)
        model.train()
        perm = torch.randperm(len(train_set), generator=g)
        total = n = 0.0
        for i in range(0, len(perm), tc.batch):
            idx = perm[i : i + tc.batch]
            x, s = augment(x_all[idx], s_all[idx], tc, g)
            steer, logit = model(x)
            loss, _, _ = dronet_loss(steer, logit, s, c_all[idx], b, k)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += loss.item() * len(idx)
            n += len(idx)
        vm = evaluate(model, val_set)
        row = {
            "epoch": epoch,
            "beta": b,
            "k": k,
            "loss": total / max(1, n),
            "seconds": time.perf_counter() - t0,
            **{f"val_{m}": vm[m] for m in ("accuracy", "precision", "recall", "f1", "auc", "steering_rmse")},
        }
        history.append(row)
        log.info(json.dumps({key: round(v, 4) if isinstance(v, float) else v for key, v in row.items()}))
        key = (vm["f1"], -vm["steering_rmse"])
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
    from services.collision.infer import load_model

    model = load_model(checkpoint)
    x = torch.zeros(1, 1, model.cfg.crop, model.cfg.crop)
    with warnings.catch_warnings():  # the TorchScript exporter is deprecated but needs no onnxscript at run time
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model,
            (x,),
            str(path),
            input_names=["image"],
            output_names=["steering", "logit"],
            dynamic_axes={"image": {0: "batch"}},
            dynamo=False,
        )
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv train collision", description=__doc__.split("\n")[0])
    p.add_argument(
        "--data",
        required=True,
        help="dataset dir from `uavugv dataset generate --task collision` (DIR1,DIR2 joins several)",
    )
    p.add_argument("--out", required=True, help="run dir: checkpoint.pt, model.onnx, history.json, metrics.json")
    d = TrainConfig()
    for f, v in asdict(d).items():
        if f in ("preset",):
            continue
        kind = (lambda s: s.lower() in ("1", "true", "yes")) if isinstance(v, bool) else type(v)
        p.add_argument("--" + f.replace("_", "-"), type=kind, default=v, help=f"default: {v}")
    p.add_argument("--preset", choices=sorted(PRESETS), default=d.preset)
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(message)s")
    tc = TrainConfig(**{f: getattr(args, f) for f in asdict(d)})
    torch.set_num_threads(tc.threads)
    cfg = PRESETS[tc.preset]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    train_set, val_set = load_collision(args.data, cfg, "train"), load_collision(args.data, cfg, "val")
    best = train(train_set, val_set, tc, out, cfg)
    export_onnx(out / "checkpoint.pt", out / "model.onnx")
    (out / "metrics.json").write_text(json.dumps(best, indent=1))
    print(json.dumps({"out": str(out), **best}))
    return 0
