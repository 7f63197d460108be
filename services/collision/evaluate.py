"""`uavugv eval collision` and `uavugv bench collision`.

eval: accuracy, precision, recall, f1, auc (collision at probability >= threshold) and steering RMSE on a dataset
split (default: every frame, which is what a held-out generated set is). bench: per-frame latency of the whole
inference path (preprocess from a 640x640 frame + network) for each backend, on one thread: wall-clock p50/p99
and the thread's CPU time p50 (the cost of a frame, apart from waiting for a core), with the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

from services.collision.data import load_collision
from services.collision.infer import DEFAULT_WEIGHTS, load_model, make_predictor
from services.collision.train import evaluate


def eval_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv eval collision", description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help=f"checkpoint (default: {DEFAULT_WEIGHTS})")
    p.add_argument("--split", default="all", choices=["all", "train", "val", "test"])
    p.add_argument("--threshold", type=float, default=0.5)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    model = load_model(args.weights)
    ds = load_collision(args.data, model.cfg, args.split)
    if not len(ds):
        print(f"no frames in split {args.split!r} of {args.data}", file=sys.stderr)
        return 1
    m = evaluate(model, ds, args.threshold)
    out = {
        "frames": len(ds),
        "split": args.split,
        "weights": args.weights,
        **{k: round(m[k], 4) for k in ("accuracy", "precision", "recall", "f1", "auc", "steering_rmse")},
        "positives": int(m["tp"] + m["fn"]),
        "fp": int(m["fp"]),
        "fn": int(m["fn"]),
    }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>14}: {v}")
    return 0


def bench_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv bench collision", description="per-frame collision inference latency")
    p.add_argument("--weights", default=str(DEFAULT_WEIGHTS))
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--size", type=int, default=640, help="input frame side (C1 default 640)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (16, args.size, args.size), dtype=np.uint8)
    out: dict[str, object] = {
        "frame": f"{args.size}x{args.size}",
        "threads": args.threads,
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "cores": os.cpu_count(),
    }
    for backend in ("onnx", "torch"):
        pred = make_predictor(Path(args.weights), backend, args.threads)
        name = type(pred).__name__.replace("Predictor", "").lower()
        for i in range(20):
            pred.predict(frames[i % 16])
        ms, cpu = [], []
        for i in range(args.frames):
            t, c = time.perf_counter(), time.thread_time()
            pred.predict(frames[i % 16])
            ms.append((time.perf_counter() - t) * 1e3)
            cpu.append((time.thread_time() - c) * 1e3)
        out[f"{name}_ms_p50"] = round(float(np.percentile(ms, 50)), 3)
        out[f"{name}_ms_p99"] = round(float(np.percentile(ms, 99)), 3)
        # CPU time of this thread per frame: what a frame costs, apart from waiting for a core on a busy machine.
        out[f"{name}_cpu_ms_p50"] = round(float(np.percentile(cpu, 50)), 3)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>14}: {v}")
    return 0
