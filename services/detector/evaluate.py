"""`uavugv eval detector`: run the full inference path (letterbox, network, NMS, back to source pixels) over a
dataset split and print COCO-style mAP plus precision/recall at the best-F1 confidence and the time per image.

mAP needs the low-confidence tail, so detection here runs at conf 0.001, NMS IoU 0.6, 100 boxes per image
(COCO's and YOLOv5 val's settings); the service runs at its own, higher, threshold.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from services.common.cli import unit_interval
from services.detector.data import YoloDataset, list_split, read_gray, read_labels, xywhn_to_xyxy
from services.detector.infer import Detector, nms_postprocess
from services.detector.metrics import DetectionMetrics, box_iou, evaluate, label_matches, on_nothing, overlapping
from services.detector.pairs_pass import PairsPass, add_pairs_options, pairs_pass
from services.detector.refine import DEFAULT_REFINE, RefineConfig
from services.detector.split import DEFAULT_SPLIT, SplitConfig


def validate(
    model: nn.Module, ds: YoloDataset, batch: int = 16, conf: float = 0.001, iou: float = 0.6
) -> DetectionMetrics:
    """mAP of a model on a (letterboxed, non-augmented) dataset in input pixels: the per-epoch val."""
    model.eval()
    preds, gts = [], []
    s = ds.imgsz
    with torch.inference_mode():
        for k in range(0, len(ds), batch):
            items = [ds[i] for i in range(k, min(k + batch, len(ds)))]
            x = torch.stack([im for im, _ in items]).float() / 255.0
            out = model(x)
            assert isinstance(out, torch.Tensor)
            preds += nms_postprocess(out.numpy(), conf, iou, max_det=100)
            for _, lab in items:
                lab = lab.numpy()
                xy = (
                    np.c_[
                        lab[:, 2] - lab[:, 4] / 2,
                        lab[:, 3] - lab[:, 5] / 2,
                        lab[:, 2] + lab[:, 4] / 2,
                        lab[:, 3] + lab[:, 5] / 2,
                    ]
                    * s
                )
                gts.append(np.c_[lab[:, 1], xy])
    return evaluate(preds, gts)


# The detector service's default confidence and the heading tracker's new-track score (TrackerConfig.new_track).
ON_NOTHING_CONF = (0.25, 0.6)

Flags = dict[str, list[tuple[float, float, float, float, bool, bool]]]


@functools.cache
def _flag_table(root: str) -> Flags:
    """frames.csv under `root` (resolved): image path -> [(x1, y1, x2, y2, occluded, cut_off)]; {} without one."""
    table: Flags = {}
    path = Path(root) / "frames.csv"
    if path.is_file():
        with path.open(newline="") as f:
            for r in csv.DictReader(f):
                if "occluded" not in r:
                    break
                occ, cut = r["occluded"] == "1", r.get("cut_off", "0") == "1"
                box = (float(r["x1"]), float(r["y1"]), float(r["x2"]), float(r["y2"]), occ, cut)
                table.setdefault(str(Path(root) / r["image"]), []).append(box)
    return table


def label_flags(image: Path, gt_xyxy: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Per label box, (occluded, cut_off) as the sim flagged them (under half visible; cut off by the border);
    None when the dataset has no frames.csv flags. Label boxes are matched to frames.csv rows by IoU (same box,
    rounding)."""
    image = Path(image).resolve()
    table = _flag_table(str(image.parent.parent.parent))  # DIR/images/<split>/<file>
    if not table:
        return None
    rows = table.get(str(image))
    if rows is None or not len(gt_xyxy):
        return np.zeros(len(gt_xyxy), bool), np.zeros(len(gt_xyxy), bool)
    ref = np.array([r[:4] for r in rows], float)
    iou = box_iou(gt_xyxy, ref)
    best, hit = iou.argmax(1), iou.max(1) > 0.5
    return np.array([rows[b][4] for b in best], bool) & hit, np.array([rows[b][5] for b in best], bool) & hit


def run_eval(
    data: str,
    weights: str | None,
    split: str,
    imgsz: int | None,
    backend: str,
    threads: int,
    limit: int | None = None,
    refine: RefineConfig | None = DEFAULT_REFINE,
    split_merged: SplitConfig | None = DEFAULT_SPLIT,
    iou: float = 0.6,
    tta: bool = False,
    merge_iou: float = 0.0,
    pairs: PairsPass | None = None,
) -> dict[str, Any]:
    paths = list_split(data, split)[:limit]
    if not paths:
        raise FileNotFoundError(f"no images for split {split!r} under {data}/images")
    det = Detector(
        weights,
        backend=backend,
        threads=threads,
        imgsz=imgsz,
        conf=0.001,
        iou=iou,
        max_det=100,
        refine=refine,
        split=split_merged,
        tta=tta,
        merge_iou=merge_iou,
    )
    splitter = None if pairs is None else pairs.load()
    preds, gts, times = [], [], []
    ignore: list[np.ndarray] = []
    groups: dict[str, list[np.ndarray]] = {"clean": [], "overlap": [], "occluded": [], "cut_off": []}
    for p in paths:
        img = read_gray(p)
        h, w = img.shape
        lab = read_labels(p)
        gts.append(np.c_[lab[:, 0], xywhn_to_xyxy(lab[:, 1:], w, h)])
        flags = label_flags(p, gts[-1][:, 1:5])
        pair = overlapping(gts[-1][:, 1:5])
        if flags is not None:
            occ, cut = flags
            ignore.append(occ | cut)
            groups["occluded"].append(occ & ~cut)
            groups["cut_off"].append(cut)
            groups["clean"].append(~(occ | cut | pair))
        groups["overlap"].append(pair)
        t0 = time.perf_counter()
        pred = det([img])[0]
        if splitter is not None and pairs is not None:
            pred = splitter.split(img, pred, pairs.min_score)
        preds.append(pred)
        times.append((time.perf_counter() - t0) * 1e3)
    m = evaluate(preds, gts)
    # The same predictions with the UGVs the sim flags (under half visible, or cut off by the border) counted
    # neither way: where the remaining misses are, and the figure comparable to a benchmark that leaves those out.
    extra: dict[str, Any] = {}
    if len(ignore) == len(gts):  # every image's dataset has the sim's flags
        u = evaluate(preds, gts, ignore=ignore)
        extra = {
            "map50_unflagged": round(u.map50, 4),
            "map50_95_unflagged": round(u.map50_95, 4),
            "flagged_boxes": int(sum(int(f.sum()) for f in ignore)),
        }
    # Recall per group of labels at the best-F1 confidence, and how tight the found boxes are: where the misses
    # are. (A per-group mAP would charge every false positive in the set to each group.) A label may be in
    # `overlap` and in one of the sim's flags; `clean` is in none.
    found = label_matches(preds, gts, m.f1_conf)
    for name, masks in groups.items():
        if len(masks) != len(gts) or not sum(int(x.sum()) for x in masks):
            continue
        ious = np.concatenate([f[x] for f, x in zip(found, masks, strict=True)])
        extra.setdefault("groups", {})[name] = {
            "boxes": len(ious),
            "recall": round(float((ious > 0).mean()), 4),
            "iou_mean": round(float(ious[ious > 0].mean()), 4) if (ious > 0).any() else 0.0,
        }
    # Boxes on no UGV at all at the service's confidence and at the one the heading tracker starts a track at:
    # what a user sees as phantoms, which precision at the best-F1 confidence folds in with near misses.
    extra["on_nothing"] = {
        str(c): dict(zip(("boxes", "images"), on_nothing(preds, gts, c), strict=True)) for c in ON_NOTHING_CONF
    }
    return {
        "map50": round(m.map50, 4),
        "map50_95": round(m.map50_95, 4),
        "precision": round(m.precision, 4),
        "recall": round(m.recall, 4),
        "f1_conf": round(m.f1_conf, 3),
        "images": m.images,
        "boxes": int(sum(len(g) for g in gts)),
        **extra,
        "ms_per_image": round(float(np.mean(times)), 2),
        "ms_p50": round(float(np.median(times)), 2),
        "imgsz": det.imgsz,
        "refine": refine is not None,
        "split_merged": split_merged is not None,
        "backend": det.backend,
        "threads": threads,
        "nms_iou": iou,
        "tta": tta,
        "merge_iou": merge_iou,
        "pairs": None if pairs is None else pairs.record(),
        "weights": str(det.weights),
        "data": str(data),
        "split": split,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="uavugv eval detector", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="dataset root in YOLO layout")
    p.add_argument("--weights", default=None, help=".onnx or .pt (default: the shipped ONNX model)")
    p.add_argument("--split", default="test", choices=["test", "val", "train", "all"])
    p.add_argument("--imgsz", type=int, default=None, help="network input size (default: the model's)")
    p.add_argument("--backend", default="auto", choices=["auto", "onnx", "torch"])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--limit", type=int, default=None, help="only the first N images")
    p.add_argument(
        "--refine",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="second pass on a full-resolution crop around each box with score >= --refine-conf (default: on)",
    )
    p.add_argument("--refine-conf", type=float, default=RefineConfig.conf)
    p.add_argument(
        "--split-merged",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="split a box that spans two overlapping UGVs into the two it suppressed (split.py; default: on)",
    )
    p.add_argument("--iou", type=float, default=0.6, help="NMS IoU threshold (default 0.6, YOLOv5 val's)")
    p.add_argument(
        "--tta", action="store_true", help="the first pass on the frame and its mirror (detector HISTORY.md)"
    )
    p.add_argument("--merge-iou", type=unit_interval, default=0.0, help="merge-NMS at this IoU (0: off)")
    add_pairs_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    if a.backend == "torch":
        import torch

        torch.set_num_threads(a.threads)
    cfg = RefineConfig(conf=a.refine_conf) if a.refine else None
    merged = DEFAULT_SPLIT if a.split_merged else None
    res = run_eval(
        a.data, a.weights, a.split, a.imgsz, a.backend, a.threads, a.limit, cfg, merged, a.iou, a.tta, a.merge_iou,
        pairs_pass(a),
    )  # fmt: skip
    if a.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>14}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
