"""`uavugv train heading`: fit the heading network on a generated dataset's train split.

Defaults are the paper's (preset `paper`: MSE, Adam lr 1e-3, batch 32, 100 epochs, last epoch kept); presets
and flags change one thing at a time so every variant can be measured against it. Training is full-precision
on CPU with one thread; `--ensemble K` trains K members at once (seeds S, S+1, ...).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from services.common.cli import positive_int
from services.heading.baseline import Camera, camera_for_dataset
from services.heading.dataset import Rows, load_rows
from services.heading.features import NEEDS_CAMERA, Normaliser, box_features
from services.heading.model import PRESETS, ModelConfig, Predictor, TrainConfig, build_members, forward

log = logging.getLogger("heading.train")


def metrics(pred: np.ndarray, true: np.ndarray) -> dict[str, float | int]:
    """The paper's Table II figures (and the max abs error of its Fig. 5)."""
    err = np.asarray(pred, float) - np.asarray(true, float)
    if err.size == 0:
        return {
            "mse_deg2": float("nan"),
            "mae_deg": float("nan"),
            "rmse_deg": float("nan"),
            "max_abs_deg": float("nan"),
            "n": 0,
        }
    mse = float(np.mean(err**2))
    return {
        "mse_deg2": mse,
        "mae_deg": float(np.mean(np.abs(err))),
        "rmse_deg": math.sqrt(mse),
        "max_abs_deg": float(np.max(np.abs(err))),
        "n": int(err.size),
    }


def features_for(rows: Rows, model: ModelConfig, camera: Camera | None, xyxy: np.ndarray | None = None) -> np.ndarray:
    cam = camera if model.features in NEEDS_CAMERA else None
    return box_features(rows.xyxy if xyxy is None else xyxy, rows.width, rows.height, model.features, cam)


def fit(
    x: np.ndarray,
    y: np.ndarray,
    model: ModelConfig,
    train: TrainConfig,
    members: int = 1,
    seeds: list[int] | None = None,
    log_every: int = 0,
) -> Predictor:
    """Train `members` independent networks (seeds `train.seed + k` unless given) on features x (N, F) and
    headings y (N,) in degrees."""
    import torch

    torch.set_num_threads(1)
    seeds = seeds if seeds is not None else [train.seed + k for k in range(members)]
    y = y - model.offset_deg(x)  # residual models learn the correction to the baseline
    norm = Normaliser.fit(x, y) if model.standardise else Normaliser.identity(x.shape[1])
    X, Y = torch.from_numpy(norm.x(x)), torch.from_numpy(norm.y(y))
    params = build_members(model, seeds)
    opt = torch.optim.Adam(params, lr=train.lr)
    shufflers = [torch.Generator().manual_seed(10_007 * int(s) + 1) for s in seeds]
    n, bs = len(X), train.batch
    total = train.epochs * math.ceil(n / bs)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt,
        (lambda step: 0.5 * (1 + math.cos(math.pi * step / total)))
        if train.schedule == "cosine"
        else (lambda step: 1.0),
    )
    for epoch in range(train.epochs):
        perm = torch.stack([torch.randperm(n, generator=g) for g in shufflers])  # (K, N)
        xp, yp = X[perm], Y[perm]  # (K, N, F), (K, N)
        running = torch.zeros(len(seeds))
        for s in range(0, n, bs):
            pred = forward(params, xp[:, s : s + bs])  # (K, B)
            per_member = ((pred - yp[:, s : s + bs]) ** 2).mean(dim=1)  # (K,)
            opt.zero_grad(set_to_none=True)
            per_member.sum().backward()
            opt.step()
            sched.step()
            running += per_member.detach() * pred.shape[1]
        if log_every and (epoch + 1) % log_every == 0:
            log.info(
                "epoch %d/%d  train mse (normalised units) %.5f", epoch + 1, train.epochs, float(running.mean()) / n
            )
    return Predictor.from_params(params, norm, model, train)


def resolve_config(args: argparse.Namespace) -> tuple[ModelConfig, TrainConfig]:
    preset = PRESETS[args.preset]
    model, train = replace(preset.model), replace(preset.train)
    if args.features:
        model.features = args.features
    if args.hidden:
        model.hidden = tuple(int(v) for v in args.hidden.split(","))
    if args.standardise is not None:
        model.standardise = args.standardise
    if getattr(args, "residual", None) is not None:
        model.residual = args.residual
    for key in ("epochs", "lr", "batch", "schedule", "seed", "boxes"):
        if getattr(args, key) is not None:
            setattr(train, key, getattr(args, key))
    return model, train


def add_second_pass_arg(p: argparse.ArgumentParser) -> None:
    """`--second-pass/--no-second-pass`: whether detector boxes come with the detector's second pass."""
    p.add_argument(
        "--second-pass",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="--boxes detector: the detector's second pass on full-resolution crops (on; the live service: off)",
    )


def add_common_args(p: argparse.ArgumentParser, many: bool = False) -> None:
    what = "dataset folder(s) with frames.csv, comma-separated" if many else "dataset folder with frames.csv"
    p.add_argument("--data", default="data/heading_train", help=what)
    if many:
        p.add_argument("--boxes", default=None, help="where boxes come from: truth, detector, or truth,detector")
    else:
        p.add_argument("--boxes", choices=["truth", "detector"], default=None, help="where boxes come from")
    p.add_argument("--detector-weights", default=None, help="detector model for --boxes detector")
    add_second_pass_arg(p)
    p.add_argument("--fov-deg", type=float, default=60.0, help="vertical camera FOV when the dataset does not say")
    p.add_argument("--pitch-deg", type=float, default=20.0, help="camera pitch when the dataset does not say")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv train heading", description=__doc__)
    add_common_args(p)
    p.add_argument("--out", required=True, help="run folder: heading.json (checkpoint) and train.json")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    p.add_argument("--features", choices=["paper", "box", "geo"], default=None)
    p.add_argument("--hidden", default=None, help="hidden widths, e.g. 128,128,64")
    p.add_argument("--standardise", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--residual", action=argparse.BooleanOptionalAction, default=None)
    p.add_argument("--epochs", type=positive_int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--batch", type=int, default=None)
    p.add_argument("--schedule", choices=["constant", "cosine"], default=None)
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--ensemble", type=int, default=1, help="members trained at once; their spread = uncertainty")
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    model, train = resolve_config(args)
    rows = load_rows(args.data)
    camera = camera_for_dataset(args.data, int(rows.width[0]), int(rows.height[0]), args.fov_deg, args.pitch_deg)
    xyxy, usable = boxes_for(rows, args.data, train.boxes, args.detector_weights, args.second_pass)
    keep = rows.clean & usable
    x = features_for(rows, model, camera, xyxy)
    tr = keep & (rows.split == "train")
    log.info(
        "training %s on %d rows (%d left out: occluded/cut off/unmatched), model %s, train %s",
        args.preset,
        int(tr.sum()),
        int(((rows.split == "train") & ~keep).sum()),
        asdict(model),
        asdict(train),
    )
    t0 = time.monotonic()
    pred = fit(x[tr], rows.heading_deg[tr], model, train, members=args.ensemble, log_every=10)
    seconds = time.monotonic() - t0
    report: dict[str, Any] = {"preset": args.preset, "train_s": round(seconds, 1), "camera": asdict(camera)}
    for split in ("train", "val", "test"):
        m = keep & (rows.split == split)
        report[split] = metrics(pred.predict(x[m])[0], rows.heading_deg[m])
    pred.metrics = report
    out = Path(args.out)
    pred.save(out / "heading.json")
    (out / "train.json").write_text(json.dumps(report, indent=2))
    print(json.dumps({k: report[k] for k in ("preset", "train_s", "val", "test")}))
    return 0


def boxes_for(
    rows: Rows, data_dir: str, source: str, weights: str | None, second_pass: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Boxes to compute features from, and which rows have one: truth boxes for all, or each ground-truth box's
    matched detection (IoU >= 0.5), with or without the detector's second pass."""
    if source == "truth":
        return rows.xyxy, np.ones(len(rows), bool)
    from services.heading.detector_adapter import matched_detections

    return matched_detections(rows, data_dir, weights, second_pass)


if __name__ == "__main__":
    sys.exit(main())
