"""`uavugv eval detector`: run the full inference path (letterbox, network, NMS, back to source pixels) over a
dataset split and print COCO-style mAP plus precision/recall at the best-F1 confidence and the time per image.

mAP needs the low-confidence tail, so detection here runs at conf 0.001, NMS IoU 0.6, 100 boxes per image
(COCO's and YOLOv5 val's settings); the service runs at its own, higher, threshold.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np
import torch
from torch import nn

from services.detector.data import YoloDataset, list_split, read_gray, read_labels, xywhn_to_xyxy
from services.detector.infer import Detector, nms_postprocess
from services.detector.metrics import DetectionMetrics, evaluate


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


def run_eval(
    data: str, weights: str | None, split: str, imgsz: int | None, backend: str, threads: int, limit: int | None = None
) -> dict[str, Any]:
    paths = list_split(data, split)[:limit]
    if not paths:
        raise FileNotFoundError(f"no images for split {split!r} under {data}/images")
    det = Detector(weights, backend=backend, threads=threads, imgsz=imgsz, conf=0.001, iou=0.6, max_det=100)
    preds, gts, times = [], [], []
    for p in paths:
        img = read_gray(p)
        h, w = img.shape
        lab = read_labels(p)
        gts.append(np.c_[lab[:, 0], xywhn_to_xyxy(lab[:, 1:], w, h)])
        t0 = time.perf_counter()
        preds.append(det([img])[0])
        times.append((time.perf_counter() - t0) * 1e3)
    m = evaluate(preds, gts)
    return {
        "map50": round(m.map50, 4),
        "map50_95": round(m.map50_95, 4),
        "precision": round(m.precision, 4),
        "recall": round(m.recall, 4),
        "f1_conf": round(m.f1_conf, 3),
        "images": m.images,
        "boxes": int(sum(len(g) for g in gts)),
        "ms_per_image": round(float(np.mean(times)), 2),
        "ms_p50": round(float(np.median(times)), 2),
        "imgsz": det.imgsz,
        "backend": det.backend,
        "threads": threads,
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
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    if a.backend == "torch":
        import torch

        torch.set_num_threads(a.threads)
    res = run_eval(a.data, a.weights, a.split, a.imgsz, a.backend, a.threads, a.limit)
    if a.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:>14}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
