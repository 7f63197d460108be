"""`uavugv bench detector`: milliseconds per 640x640 source frame — letterbox, network, NMS, boxes back in
source pixels — for eager PyTorch and ONNX Runtime (CPU, 2 threads) at input sizes 320/416/640, and ONNX Runtime
with the second pass on crops (`onnxruntime+refine`, what the service runs; its cost grows with the boxes found,
so `boxes` says how many the frame gave: `--data DIR` takes a real frame with UGVs in it).

The shipped checkpoint is re-exported at each size, so every figure is the same network.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _frame(data: str | None) -> np.ndarray:
    if data:
        from services.detector.data import list_split, read_gray, read_labels

        # The busiest of the first 100 frames: the second pass costs per box, so time it where there is work.
        paths = list_split(data, "all")[:100]
        if paths:
            return read_gray(max(paths, key=lambda p: len(read_labels(p))))
    import cv2

    rng = np.random.default_rng(0)
    img = rng.normal(110, 15, (640, 640)).clip(0, 255).astype(np.uint8)
    cv2.rectangle(img, (250, 300), (390, 390), 40, -1)
    return img


def _time(fn: Any, frame: np.ndarray, n: int, warmup: int) -> dict[str, float]:
    for _ in range(warmup):
        boxes = len(fn([frame])[0])
    ts, cpu = [], []
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        fn([frame])
        ts.append((time.perf_counter() - t0) * 1e3)
        cpu.append((time.process_time() - c0) * 1e3)
    # CPU time (all threads) next to wall time: on a shared machine the wall time includes waiting for a core.
    return {
        "p50_ms": round(float(np.percentile(ts, 50)), 2),
        "p99_ms": round(float(np.percentile(ts, 99)), 2),
        "mean_ms": round(float(np.mean(ts)), 2),
        "cpu_ms_p50": round(float(np.percentile(cpu, 50)), 2),
        "n": n,
        "boxes": boxes,
    }


def run_bench(
    weights: str | None, sizes: list[int], threads: int, n: int, data: str | None, backends: list[str]
) -> dict[str, Any]:
    import torch

    from services.detector.infer import DEFAULT_CKPT, Detector, export_onnx, load_checkpoint
    from services.detector.refine import RefineConfig

    torch.set_num_threads(threads)
    ckpt = weights or str(DEFAULT_CKPT)
    model, _ = load_checkpoint(ckpt)
    frame = _frame(data)
    out: dict[str, Any] = {
        "weights": ckpt,
        "threads": threads,
        "frame": list(frame.shape),
        "cpu": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "loadavg_start": round(os.getloadavg()[0], 2),
        "results": {
            b: {} for b in backends + (["onnxruntime+refine", "onnxruntime+tta"] if "onnxruntime" in backends else [])
        },
    }
    with tempfile.TemporaryDirectory() as tmp:
        for s in sizes:
            if "pytorch" in backends:
                det = Detector(ckpt, backend="torch", threads=threads, imgsz=s, refine=None)
                out["results"]["pytorch"][str(s)] = _time(det, frame, max(n // 3, 10), 3)
            if "onnxruntime" in backends:
                path = export_onnx(model, s, Path(tmp) / f"det{s}.onnx")
                det = Detector(path, backend="onnx", threads=threads, imgsz=s, refine=None)
                out["results"]["onnxruntime"][str(s)] = _time(det, frame, n, 10)
                det.refine = RefineConfig()
                out["results"]["onnxruntime+refine"][str(s)] = _time(det, frame, n, 10)
                det.refine, det.tta, det.merge_iou = None, True, 0.7  # the first pass on both views, merged
                out["results"]["onnxruntime+tta"][str(s)] = _time(det, frame, n, 10)
    out["loadavg_end"] = round(os.getloadavg()[0], 2)
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="uavugv bench detector", description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", default=None, help="a checkpoint (.pt); default: the shipped one")
    p.add_argument("--sizes", default="320,416,640")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("-n", type=int, default=100, help="timed frames per ONNX size (a third of that for PyTorch)")
    p.add_argument("--data", default=None, help="take the frame from this dataset instead of a drawn one")
    p.add_argument("--backends", default="pytorch,onnxruntime")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    try:
        sizes = [int(s) for s in a.sizes.split(",") if s]
    except ValueError:
        p.error(f"--sizes {a.sizes}: comma-separated input sizes, e.g. 320,416,640")
    if not sizes or any(s < 32 or s % 32 for s in sizes):  # the network's stride: other sizes do not fit its grid
        p.error(f"--sizes {a.sizes}: every input size must be a multiple of 32 (32 or more)")
    res = run_bench(a.weights, sizes, a.threads, a.n, a.data, a.backends.split(","))
    if a.json:
        print(json.dumps(res))
    else:
        for b, per in res["results"].items():
            for s, r in per.items():
                print(f"{b:>12} @{s}: p50 {r['p50_ms']} ms  p99 {r['p99_ms']} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
