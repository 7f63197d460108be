"""`uavugv train detector`: YOLOv5's recipe on CPU — SGD with nesterov momentum, three parameter groups (decay on
conv weights only), warm-up of lr/momentum/bias-lr, gradient accumulation to a nominal batch of 64, a linear or
cosine LR schedule, an EMA of the weights (what is evaluated and shipped), mosaic closed for the last epochs.

Every epoch writes RUN/results.csv, RUN/results.png, RUN/last.pt (resumable: model, EMA, optimizer, history)
and RUN/best.pt (EMA weights + model config + train config + metrics: enough to rebuild on its own).
"""

from __future__ import annotations

import argparse
import logging
import math
import random
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, RandomSampler
from tqdm import tqdm

from services.common.checkpoint import FORMAT, load_checkpoint, save_checkpoint
from services.detector.data import AugmentConfig, YoloDataset, collate, list_split
from services.detector.ema import ModelEMA
from services.detector.evaluate import validate
from services.detector.loss import LossConfig, YoloLoss
from services.detector.model import YOLO, ModelConfig, config_for
from services.detector.plots import plot_results, write_csv

log = logging.getLogger("detector.train")
KIND = "detector"


@dataclass
class TrainConfig:
    data: str = ""
    out: str = "runs/detector"
    scale: str = "n"
    imgsz: int = 320
    epochs: int = 30
    batch: int = 16
    seed: int = 0
    workers: int = 1
    threads: int = 1
    lr0: float = 0.01
    lrf: float = 0.01
    momentum: float = 0.937
    weight_decay: float = 5e-4
    warmup_iters: int = 300
    warmup_bias_lr: float = 0.1
    warmup_momentum: float = 0.8
    nbs: int = 64  # nominal batch: gradients accumulate to it
    cos_lr: bool = False
    close_mosaic: float = 0.1  # fraction of the run at the end trained without mosaic or crops
    ema_tau: float = 2000.0
    time_budget_min: float = 0.0  # > 0: schedule on elapsed time and stop when it is spent (a shared CPU)
    grow: bool = False  # take in frames the generator adds while training runs
    min_epoch_images: int = 0  # an epoch draws at least this many (a small, growing dataset is repeated)
    val_limit: int = 0  # 0: the whole val split
    limit: int = 0  # 0: the whole train split (tests use a few images)
    channels_last: bool = True
    crop: int = 0  # > 0: train on crop x crop windows (object-centred) of the imgsz-scaled frames
    init: str = ""  # start from these weights (a checkpoint), e.g. to fine-tune at a larger imgsz
    unique_assign: bool = False  # one target per anchor and cell (loss.py); no gain measured (model card)
    keep_slivers: bool = False  # keep boxes that augmentation cuts to slivers (AugmentConfig.keep_slivers)


def lr_factor(cfg: TrainConfig, progress: float) -> float:
    """LR multiplier at `progress` in [0, 1] of the run (epochs done over epochs, or time over budget)."""
    x = min(max(progress, 0.0), 1.0)
    if cfg.cos_lr:
        return ((1 - math.cos(x * math.pi)) / 2) * (cfg.lrf - 1) + 1
    return (1 - x) * (1.0 - cfg.lrf) + cfg.lrf


def make_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.SGD:
    decay, no_decay, biases = [], [], []
    for mod in model.modules():
        if isinstance(getattr(mod, "bias", None), nn.Parameter):
            biases.append(mod.bias)
        if isinstance(mod, nn.BatchNorm2d):
            no_decay.append(mod.weight)
        elif isinstance(getattr(mod, "weight", None), nn.Parameter):
            decay.append(mod.weight)
    accumulate = max(round(cfg.nbs / cfg.batch), 1)
    wd = cfg.weight_decay * cfg.batch * accumulate / cfg.nbs
    opt = torch.optim.SGD(no_decay, lr=cfg.lr0, momentum=cfg.momentum, nesterov=True)
    opt.add_param_group({"params": decay, "weight_decay": wd})
    opt.add_param_group({"params": biases, "weight_decay": 0.0})
    return opt


def seed_all(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


class Trainer:
    def __init__(self, cfg: TrainConfig, resume: dict[str, Any] | None = None) -> None:
        self.cfg = cfg
        self.out = Path(cfg.out)
        self.out.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(cfg.threads)
        seed_all(cfg.seed)
        self.train_ds = YoloDataset(
            cfg.data,
            "train",
            cfg.imgsz,
            augment=True,
            aug=AugmentConfig(crop=cfg.crop, keep_slivers=cfg.keep_slivers),
            limit=cfg.limit or None,
            seed=cfg.seed,
            min_age_s=10.0 if cfg.grow else 0.0,
        )
        val_split = "val" if list_split(cfg.data, "val") else "train"
        self.val_ds = YoloDataset(
            cfg.data, val_split, cfg.imgsz, limit=cfg.val_limit or None, min_age_s=10.0 if cfg.grow else 0.0
        )
        mcfg = ModelConfig.from_dict(resume["model_config"]) if resume else config_for(cfg.scale)
        self.model = YOLO(mcfg)
        if cfg.init and not resume:
            init = load_checkpoint(cfg.init, KIND)
            self.model.load_state_dict({k: v.float() for k, v in init["state_dict"].items()})
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.ema = ModelEMA(self.model, tau=cfg.ema_tau)
        self.opt = make_optimizer(self.model, cfg)
        self.loss = YoloLoss(self.model, LossConfig(unique=cfg.unique_assign), imgsz=cfg.imgsz)
        self.start_epoch, self.iters, self.elapsed0, self.best_fitness = 0, 0, 0.0, -1.0
        self.history: list[dict[str, float]] = []
        if resume:
            self.model.load_state_dict(resume["train_model"])
            self.ema.load(resume["state_dict"], resume["ema_updates"])
            self.opt.load_state_dict(resume["optimizer"])
            self.start_epoch, self.iters = resume["epoch"] + 1, resume["iters"]
            self.elapsed0, self.best_fitness = resume["elapsed_s"], resume["best_fitness"]
            self.history = resume["history"]
        self.t0 = time.time()

    def elapsed(self) -> float:
        return self.elapsed0 + time.time() - self.t0

    def progress(self, epoch: float) -> float:
        if self.cfg.time_budget_min > 0:
            return self.elapsed() / (self.cfg.time_budget_min * 60)
        return epoch / max(self.cfg.epochs, 1)

    def done(self, epoch: int) -> bool:
        return epoch >= self.cfg.epochs or (self.cfg.time_budget_min > 0 and self.progress(epoch) >= 1.0)

    def loader(self, epoch: int) -> DataLoader[Any]:
        self.train_ds.epoch = epoch
        self.train_ds.mosaic_on = self.progress(epoch) < 1.0 - self.cfg.close_mosaic
        # The closing phase trains on whole frames, as inference sees them (large, close UGVs exceed a crop).
        self.train_ds.aug.crop = self.cfg.crop if self.train_ds.mosaic_on else 0
        g = torch.Generator().manual_seed(self.cfg.seed * 7919 + epoch)
        n = max(len(self.train_ds), self.cfg.min_epoch_images)
        sampler = RandomSampler(self.train_ds, num_samples=n, generator=g)
        return DataLoader(
            self.train_ds,
            batch_size=self.cfg.batch,
            sampler=sampler,
            num_workers=self.cfg.workers,
            collate_fn=collate,
            drop_last=n > self.cfg.batch,
        )

    def fit(self) -> list[dict[str, float]]:
        cfg, epoch = self.cfg, self.start_epoch
        while not self.done(epoch):
            if cfg.grow:
                added = self.train_ds.refresh() + self.val_ds.refresh()
                log.info(
                    "epoch %d: %d train / %d val frames (+%d)", epoch + 1, len(self.train_ds), len(self.val_ds), added
                )
            t0 = time.time()
            losses = self.train_epoch(epoch)
            m = validate(self.ema.ema, self.val_ds)
            row = {
                "epoch": epoch,
                "box": losses[0],
                "obj": losses[1],
                "cls": losses[2],
                "lr": self.opt.param_groups[0]["lr"],
                "map50": m.map50,
                "map50_95": m.map50_95,
                "precision": m.precision,
                "recall": m.recall,
                "train_images": len(self.train_ds),
                "epoch_s": time.time() - t0,
                "elapsed_s": self.elapsed(),
            }
            self.history.append(row)
            fitness = 0.1 * m.map50 + 0.9 * m.map50_95
            self.save(epoch, row, best=fitness > self.best_fitness, fitness=fitness)
            log.info(
                "epoch %d  box %.4f obj %.4f  mAP50 %.4f mAP50-95 %.4f  P %.3f R %.3f  %.0fs (progress %.2f)",
                epoch + 1,
                losses[0],
                losses[1],
                m.map50,
                m.map50_95,
                m.precision,
                m.recall,
                row["epoch_s"],
                self.progress(epoch + 1),
            )
            epoch += 1
        return self.history

    def train_epoch(self, epoch: int) -> list[float]:
        cfg, model = self.cfg, self.model
        model.train()
        loader = self.loader(epoch)
        nb, nw = len(loader), cfg.warmup_iters
        accumulate = max(round(cfg.nbs / cfg.batch), 1)
        mean = torch.zeros(3)
        bar = tqdm(
            loader,
            total=nb,
            desc=f"epoch {epoch + 1}",
            file=sys.stderr,
            mininterval=1.0 if sys.stderr.isatty() else 60.0,
            disable=bool(cfg.limit),
        )
        self.opt.zero_grad()
        for i, (imgs, targets) in enumerate(bar):
            ni = self.iters
            lr = cfg.lr0 * lr_factor(cfg, self.progress(epoch + i / nb))
            if ni <= nw:
                accumulate = max(1, round(float(np.interp(ni, [0, nw], [1, cfg.nbs / cfg.batch]))))
                for j, g in enumerate(self.opt.param_groups):
                    g["lr"] = float(np.interp(ni, [0, nw], [cfg.warmup_bias_lr if j == 2 else 0.0, lr]))
                    g["momentum"] = float(np.interp(ni, [0, nw], [cfg.warmup_momentum, cfg.momentum]))
            else:
                for g in self.opt.param_groups:
                    g["lr"] = lr
            x = imgs.float() / 255.0  # (B, 1, S, S)
            if cfg.channels_last:
                x = x.contiguous(memory_format=torch.channels_last)
            loss, parts = self.loss(model(x), targets)  # type: ignore[arg-type]
            loss.backward()
            self.iters += 1
            if self.iters % accumulate == 0 or i + 1 == nb:
                nn.utils.clip_grad_norm_(model.parameters(), max_norm=10.0)
                self.opt.step()
                self.opt.zero_grad()
                self.ema.update(model)
            mean = (mean * i + parts) / (i + 1)
            bar.set_postfix(box=f"{mean[0]:.4f}", obj=f"{mean[1]:.4f}", lr=f"{lr:.4f}", refresh=False)
            if cfg.time_budget_min > 0 and self.progress(epoch) >= 1.0:
                break
        return [float(v) for v in mean]

    def save(self, epoch: int, row: dict[str, float], best: bool, fitness: float) -> None:
        if best:
            self.best_fitness = fitness
        ema_sd = {k: v.detach().contiguous().clone() for k, v in self.ema.ema.state_dict().items()}
        mcfg, tcfg = self.model.cfg.to_dict(), asdict(self.cfg)
        metrics = {**row, "fitness": fitness}
        if best:
            save_checkpoint(self.out / "best.pt", KIND, ema_sd, mcfg, tcfg, metrics)
        # last.pt: the shared format plus what resuming needs (raw weights, optimizer, counters, history).
        last = {
            "format": FORMAT,
            "kind": KIND,
            "state_dict": ema_sd,
            "model_config": mcfg,
            "train_config": tcfg,
            "metrics": metrics,
            "epoch": epoch,
            "iters": self.iters,
            "elapsed_s": self.elapsed(),
            "train_model": self.model.state_dict(),
            "optimizer": self.opt.state_dict(),
            "ema_updates": self.ema.updates,
            "best_fitness": self.best_fitness,
            "history": self.history,
        }
        torch.save(last, self.out / "last.pt.tmp")
        (self.out / "last.pt.tmp").replace(self.out / "last.pt")
        write_csv(self.history, self.out / "results.csv")
        plot_results(self.history, self.out / "results.png")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="uavugv train detector", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="dataset root in YOLO layout")
    p.add_argument("--out", required=True, help="run folder (checkpoints, results.csv, results.png)")
    p.add_argument("--scale", choices=["n", "s", "tiny"], default="n")
    p.add_argument("--resume", action="store_true", help="continue OUT/last.pt (--epochs may extend it)")
    types = {f.name: f.type for f in fields(TrainConfig)}
    for f in fields(TrainConfig):
        if f.name in ("data", "out", "scale"):
            continue
        kind = {"int": int, "float": float, "str": str}.get(str(types[f.name]))
        if str(types[f.name]) == "bool":
            p.add_argument("--" + f.name.replace("_", "-"), dest=f.name, action=argparse.BooleanOptionalAction)
        else:
            p.add_argument("--" + f.name.replace("_", "-"), dest=f.name, type=kind, default=None)
    args = vars(p.parse_args(argv))
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(message)s")
    resume = None
    if args.pop("resume"):
        resume = load_checkpoint(Path(args["out"]) / "last.pt", KIND)
        base = dict(resume["train_config"])
        base.update(
            {
                k: v
                for k, v in args.items()
                if v is not None and k in ("epochs", "workers", "threads", "time_budget_min", "data", "close_mosaic")
            }
        )
        cfg = TrainConfig(**base)
    else:
        cfg = TrainConfig(**{k: v for k, v in args.items() if v is not None})
    log.info("train config: %s", asdict(cfg))
    Trainer(cfg, resume).fit()
    return 0
