"""A second look at each detector box before the heading crop model reads it: a small CNN that sees a wide crop
around the box and says where the UGV's true box is.

Why: the heading model's largest errors are boxes that are wrong, not headings read wrongly from a right box. On
the held-out close set of seed 30, v7 with ft7's boxes errs up to 1.70 deg, and up to 0.53 with the true boxes;
its eight rows whose box has IoU under 0.7 with the truth hold the whole tail (a box that stops at the pillar
hiding part of the UGV, or runs on into a neighbour). The crop model cannot fix them: its crop (`crop.PAD`, 0.15
of the box) ends where the box ends, and a wider crop at its 48 px costs it more resolution than the context
gains (heading HISTORY.md, twentieth session). So the context goes to this separate stage: a 64 px crop with half the
box's size around it on every side, enough to show the wheel beyond the pillar and where the neighbour begins.

It predicts the true box's four edges as offsets from the input box, in units of the input box's width and
height; training mirrors half the samples left-right (exact, as for the crop model), and at run time the mirrored
crop's answer is averaged in. Trained on the detector's own boxes for the training rows (matched to their true
box, as the eval matches them), jittered true boxes (some cut short on one side, as at a pillar) and the union
boxes of overlapping pairs (matched to the nearer UGV).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from services.common.cli import positive_int
from services.heading.crop import CACHE, crop_box, crops_for, export_onnx, jitter, merged, mirror, onnx_session, run_net
from services.heading.dataset import Rows, concat

log = logging.getLogger("heading.refiner")
SIZE = 64
PAD = 0.5
LIMIT = 1.0  # offsets are clipped to this many box sizes: a box so wrong is another UGV, not this one


def box_inputs(xyxy: np.ndarray, width: np.ndarray, height: np.ndarray) -> np.ndarray:
    """What the crop cannot say, since every crop is resized to one size: where the box is and how big."""
    w, h = xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]
    cx, cy = (xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2
    out = np.stack([cx / width - 0.5, cy / height - 0.5, np.log(np.maximum(w, 1) / width),
                    np.log(np.maximum(h, 1) / height)], 1)  # fmt: skip
    return np.asarray(out, np.float32)


def offsets(inp: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(N, 4) true edges relative to the input box's: (truth - input) / (w, h, w, h) of the input box."""
    w = np.maximum(inp[:, 2] - inp[:, 0], 1.0)
    h = np.maximum(inp[:, 3] - inp[:, 1], 1.0)
    return np.clip((truth - inp) / np.stack([w, h, w, h], 1), -LIMIT, LIMIT).astype(np.float32)


def apply(inp: np.ndarray, delta: np.ndarray) -> np.ndarray:
    w = np.maximum(inp[:, 2] - inp[:, 0], 1.0)
    h = np.maximum(inp[:, 3] - inp[:, 1], 1.0)
    out = inp + delta * np.stack([w, h, w, h], 1)
    out[:, 2] = np.maximum(out[:, 2], out[:, 0] + 2)  # never a box of under 2 px
    out[:, 3] = np.maximum(out[:, 3], out[:, 1] + 2)
    return out


MIRROR = np.array([-1.0, 1.0, -1.0, 1.0])  # a mirrored crop's offsets: left and right swap and change sign


def mirror_offsets(delta: np.ndarray) -> np.ndarray:
    return delta[:, [2, 1, 0, 3]] * MIRROR


def build(width: int = 32, outputs: int = 4) -> Any:
    """The refiner's network: four edge offsets out (`outputs`; the pair splitter, pairs.py, reads the same layout
    with nine)."""
    import torch
    from torch import nn

    class RefineNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            w = width
            self.conv = nn.Sequential(
                nn.Conv2d(1, w // 2, 3, 2, 1), nn.ReLU(),  # 32x32
                nn.Conv2d(w // 2, w, 3, 2, 1), nn.ReLU(),  # 16x16
                nn.Conv2d(w, 2 * w, 3, 2, 1), nn.ReLU(),  # 8x8
                nn.Conv2d(2 * w, 2 * w, 3, 1, 1), nn.ReLU(),
            )  # fmt: skip
            # 4x4 after pooling: the edges are where things are, so the layout must survive the pool
            self.head = nn.Sequential(nn.Linear(2 * w * 16 + 4, 128), nn.ReLU(), nn.Linear(128, outputs))

        def forward(self, img: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
            z = nn.functional.adaptive_avg_pool2d(self.conv(img), 4).flatten(1)
            return self.head(torch.cat([z, box], dim=1))

    return RefineNet()


class BoxRefiner:
    def __init__(self, net: Any, session: Any = None, pad: float = PAD, size: int = SIZE, net_width: int = 32) -> None:
        self.net, self.session, self.pad, self.size, self.net_width = net, session, pad, size, net_width
        self.path: Path | None = None  # the checkpoint it was loaded from (save_copy copies it whole)

    def save_copy(self, dest: Path) -> None:
        """This refiner's checkpoint and ONNX export at `dest`: copied whole (its training record kept) when it
        came from a file, else saved."""
        import shutil

        if self.path is None:
            save_refiner(self, dest, self.net_width, {})
            return
        if self.path.resolve() != dest.resolve():
            for a, b in ((self.path, dest), (self.path.with_suffix(".onnx"), dest.with_suffix(".onnx"))):
                if a.exists():
                    shutil.copyfile(a, b)

    def refine_crops(self, crops: np.ndarray, xyxy: np.ndarray, width: np.ndarray, height: np.ndarray) -> np.ndarray:
        """(N, S, S) crops cut around (N, 4) boxes -> (N, 4) refined boxes; the mirrored view averaged in."""
        if not len(crops):
            return xyxy.reshape(-1, 4).astype(float)
        n = len(crops)
        img = np.concatenate([crops, crops[:, :, ::-1]])[:, None].astype(np.float32) / np.float32(255.0)
        box = np.concatenate([box_inputs(xyxy, width, height), box_inputs(mirror(xyxy, width), width, height)])
        out = run_net(self.net, self.session, np.ascontiguousarray(img), box)
        delta = (out[:n] + mirror_offsets(out[n:])) / 2
        return apply(xyxy.astype(float), delta)

    def refine(self, img: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        """One grayscale frame's (N, 4) boxes -> refined boxes (the heading service's path)."""
        xyxy = np.asarray(xyxy, float).reshape(-1, 4)
        crops = (
            np.stack([crop_box(img, b, self.size, "fill", self.pad) for b in xyxy])
            if len(xyxy)
            else np.zeros((0, self.size, self.size), np.uint8)
        )
        h, w = img.shape[:2]
        return self.refine_crops(crops, xyxy, np.full(len(xyxy), w), np.full(len(xyxy), h))

    def refine_rows(self, rows: Rows, data_dir: str | Path, xyxy: np.ndarray) -> np.ndarray:
        """Every row's box refined, crops read from the dataset's images (cached, crops_for)."""
        crops = crops_for(rows, data_dir, xyxy, self.size, CACHE, "fill", self.pad)
        return self.refine_crops(crops, xyxy, rows.width, rows.height)


def train_refiner(
    crops: np.ndarray,
    inp: np.ndarray,
    truth: np.ndarray,
    width: np.ndarray,
    height: np.ndarray,
    epochs: int = 30,
    lr: float = 2e-3,
    batch: int = 128,
    seed: int = 0,
    net_width: int = 32,
) -> BoxRefiner:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    box, box_m = box_inputs(inp, width, height), box_inputs(mirror(inp, width), width, height)
    y = offsets(inp, truth)
    y_m = mirror_offsets(y).astype(np.float32)  # the offsets of the mirrored input box to the mirrored truth
    net = build(net_width)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * math.ceil(len(y) / batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.15)
    for epoch in range(epochs):
        net.train()
        perm = rng.permutation(len(y))
        total = 0.0
        for s in range(0, len(y), batch):
            idx = perm[s : s + batch]
            flip = rng.random(len(idx)) < 0.5
            c = crops[idx]
            img = np.where(flip[:, None, None], c[:, :, ::-1], c).astype(np.float32) / np.float32(255.0)
            b = np.where(flip[:, None], box_m[idx], box[idx])
            t = np.where(flip[:, None], y_m[idx], y[idx])
            pred = net(torch.from_numpy(np.ascontiguousarray(img[:, None])), torch.from_numpy(b))
            # smooth L1: a few boxes of another UGV (the union of a pair) must not dominate the mean
            loss = torch.nn.functional.smooth_l1_loss(pred, torch.from_numpy(t), beta=0.05)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        log.info("refiner epoch %d/%d  train loss %.5f", epoch + 1, epochs, total / len(y))
    return BoxRefiner(net, net_width=net_width)


def iou_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of each row of a with the same row of b."""
    lt, rb = np.maximum(a[:, :2], b[:, :2]), np.minimum(a[:, 2:], b[:, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), 1)
    area = lambda x: np.prod(np.clip(x[:, 2:] - x[:, :2], 0, None), 1)  # noqa: E731
    return np.asarray(inter / np.maximum(area(a) + area(b) - inter, 1e-9))


def box_report(inp: np.ndarray, out: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """IoU with the true box before and after refining: mean, and the share of boxes under 0.7 and 0.85."""
    before, after = iou_pairs(inp, truth), iou_pairs(out, truth)
    r: dict[str, Any] = {"n": int(len(truth))}
    for name, v in (("before", before), ("after", after)):
        r[name] = {"mean_iou": float(v.mean()) if len(v) else float("nan"),
                   "under_0.7": float((v < 0.7).mean()) if len(v) else float("nan"),
                   "under_0.85": float((v < 0.85).mean()) if len(v) else float("nan")}  # fmt: skip
    return r


def save_refiner(model: BoxRefiner, path: str | Path, net_width: int, metrics: dict[str, Any]) -> Path:
    """The checkpoint, and beside it its ONNX export (what load_refiner runs when onnxruntime is there)."""
    import torch

    ckpt = {"kind": "heading_refiner", "state": model.net.state_dict(), "width": net_width, "size": model.size,
            "pad": model.pad, "metrics": metrics}  # fmt: skip
    torch.save(ckpt, str(path))
    export_onnx(model.net, Path(path).with_suffix(".onnx"), 4, model.size, output="delta")
    return Path(path)


def load_refiner(path: str | Path, backend: str = "auto") -> BoxRefiner:
    import torch

    torch.set_num_threads(1)
    ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    if ckpt.get("kind") != "heading_refiner":
        raise ValueError(f"{path}: not a heading box refiner checkpoint (kind {ckpt.get('kind')!r})")
    net = build(int(ckpt["width"]))
    net.load_state_dict(ckpt["state"])
    model = BoxRefiner(net, onnx_session(path, backend), float(ckpt["pad"]), int(ckpt["size"]), int(ckpt["width"]))
    model.path = Path(path)
    return model


def training_rows(
    part: Rows,
    d: str,
    det_xyxy: np.ndarray,
    det_ok: np.ndarray,
    copies: int,
    merge: bool,
    rng: np.random.Generator,
    shrink: float,
) -> tuple[Rows, np.ndarray, np.ndarray]:
    """One dataset's (rows, input boxes, true boxes): the detector's boxes, `copies` jittered true boxes, the
    union boxes of overlapping pairs, in that order; clean rows only (the eval leaves the flagged ones out)."""
    rows_l, inp_l = [part.take(det_ok & part.clean)], [det_xyxy[det_ok & part.clean]]
    clean = part.take(part.clean)
    for _ in range(copies):
        rows_l.append(clean)
        inp_l.append(jitter(clean.xyxy, clean.width, clean.height, rng, shrink))
    if merge:
        idx, union = merged(part)
        ok = part.clean[idx]
        rows_l.append(part.take(idx[ok]))
        inp_l.append(union[ok])
    rows = concat(rows_l)
    return rows, np.concatenate(inp_l), rows.xyxy.copy()


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json
    import time

    from services.heading.dataset import load_rows
    from services.heading.train import add_second_pass_arg, boxes_for

    p = argparse.ArgumentParser(prog="uavugv train heading-refiner", description=__doc__)
    p.add_argument("--data", required=True, help="dataset folders with images, comma-separated")
    p.add_argument(
        "--detector-weights", default=None, help="the detector whose boxes it learns to fix (default: shipped)"
    )
    add_second_pass_arg(p)
    p.add_argument("--out", required=True)
    p.add_argument("--epochs", type=positive_int, default=30)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--width", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jitter", type=int, default=2, help="jittered copies of each true box (crop.jitter)")
    p.add_argument("--shrink", type=float, default=0.2, help="share of jittered boxes cut short on one side")
    p.add_argument("--no-merge", action="store_true", help="leave out the union boxes of overlapping pairs")
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    dirs = [d for d in args.data.split(",") if d]
    if not dirs:
        raise SystemExit("--data: at least one dataset folder")
    t0 = time.monotonic()
    train, held = [], []  # (crops, input, truth, width, height) per dataset: train split, and val+test detector boxes
    for k, d in enumerate(dirs):
        part = load_rows(d)
        det_xyxy, det_ok = boxes_for(part, d, "detector", args.detector_weights, args.second_pass)
        rng = np.random.default_rng([args.seed, k])
        rows, inp, truth = training_rows(part, d, det_xyxy, det_ok, args.jitter, not args.no_merge, rng, args.shrink)
        crops = crops_for(rows, d, inp, SIZE, CACHE, "fill", PAD)
        tr = rows.split == "train"
        train.append((crops[tr], inp[tr], truth[tr], rows.width[tr], rows.height[tr]))
        ev = ~tr & (np.arange(len(rows)) < int((det_ok & part.clean).sum()))  # the detector's boxes come first
        held.append((crops[ev], inp[ev], truth[ev], rows.width[ev], rows.height[ev]))
        log.info("%s: %d train boxes (%.0f s)", d, int(tr.sum()), time.monotonic() - t0)
    cat = [np.concatenate(x) for x in zip(*train, strict=True)]
    t0 = time.monotonic()
    model = train_refiner(*cat, epochs=args.epochs, lr=args.lr, seed=args.seed, net_width=args.width)
    hc, hi, ht, hw, hh = (np.concatenate(x) for x in zip(*held, strict=True))
    report = {"model": "heading_refiner", "data": dirs, "epochs": args.epochs, "seed": args.seed,
              "jitter": args.jitter, "shrink": args.shrink, "merge": not args.no_merge, "train_rows": int(len(cat[0])),
              "train_s": round(time.monotonic() - t0, 1),
              "val_test_detector_boxes": box_report(hi, model.refine_crops(hc, hi, hw, hh), ht)}  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_refiner(model, out / "heading_refiner.pt", args.width, report)
    (out / "train.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
