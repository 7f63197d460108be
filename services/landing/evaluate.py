"""`uavugv eval landing`: precision, recall and offset error of a pad detector on a landing dataset.

`--method learned` (PadNet, the default), `classical` (contours + template), or `both` (one JSON object per method,
and the per-kind recall/false-positive table that decided between them). Offset error: mean Euclidean error of the
pad centre over true positives, in normalised image units (1.0 = half the image width); also in pixels.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict

import numpy as np

from services.landing.data import LandingSet, load_landing
from services.landing.infer import DEFAULT_WEIGHTS, make_estimator
from services.landing.train import landing_metrics


def run_method(ds: LandingSet, method: str, weights: str, threshold: float | None, threads: int) -> dict[str, object]:
    est = make_estimator(method, weights, "onnx", threads, threshold)
    vis, box, ms = np.zeros(len(ds)), np.zeros((len(ds), 3)), []
    for i, img in enumerate(ds.images):
        t = time.perf_counter()
        e = est.estimate(img)
        ms.append((time.perf_counter() - t) * 1e3)
        vis[i] = e.confidence if method == "learned" else float(e.visible)
        box[i] = (e.offset_x, e.offset_y, e.size)
    thr = (0.5 if threshold is None else threshold) if method == "learned" else 0.5
    m = landing_metrics(vis, box, ds.visible, ds.target, thr)
    width = ds.images[0].shape[1] if ds.images else 1
    per_kind: dict[str, dict[str, int]] = defaultdict(lambda: {"n": 0, "said_visible": 0})
    for k, truth, v in zip(ds.kinds, ds.visible, vis >= thr, strict=True):
        per_kind[k or ("pad" if truth else "none")]["n"] += 1
        per_kind[k or ("pad" if truth else "none")]["said_visible"] += int(v)
    return {
        "method": method,
        "frames": len(ds),
        **{
            k: round(float(m[k]), 4)
            for k in ("precision", "recall", "f1", "accuracy", "offset_error", "offset_error_p95", "size_error")
        },
        "offset_error_px": round(float(m["offset_error"]) * width / 2, 2),
        "fp": int(m["fp"]),
        "fn": int(m["fn"]),
        "positives": int(m["tp"] + m["fn"]),
        "ms_p50": round(float(np.percentile(ms, 50)), 3) if ms else 0.0,
        "per_kind": dict(sorted(per_kind.items())),
    }


def sweep(ds: LandingSet, method: str, weights: str, threads: int) -> list[dict[str, float]]:
    """Precision/recall/offset error over a grid of thresholds, from one pass (the detector never thresholds)."""
    est = make_estimator(method, weights, "onnx", threads, 0.0 if method == "learned" else -1.0)
    conf, box = np.zeros(len(ds)), np.zeros((len(ds), 3))
    for i, img in enumerate(ds.images):
        e = est.estimate(img)
        # classical: the template score in [-1, 1]; learned: the visibility probability
        conf[i] = e.confidence * 2.0 - 1.0 if method == "classical" else e.confidence
        box[i] = (e.offset_x, e.offset_y, e.size)
    grid = np.round(np.arange(0.2, 0.85, 0.05), 2) if method == "classical" else [0.1, 0.3, 0.5, 0.7, 0.9, 0.95]
    rows = []
    for thr in grid:
        m = landing_metrics(conf, box, ds.visible, ds.target, float(thr))
        rows.append(
            {
                "threshold": float(thr),
                **{k: round(float(m[k]), 4) for k in ("precision", "recall", "f1", "offset_error")},
            }
        )
    return rows


def eval_main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv eval landing", description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True)
    p.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help=f"PadNet checkpoint (default: {DEFAULT_WEIGHTS})")
    p.add_argument("--method", choices=["learned", "classical", "both"], default="learned")
    p.add_argument("--split", default="all", choices=["all", "train", "val", "test"])
    p.add_argument("--threshold", type=float, default=None, help="learned: probability; classical: template score")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--sweep", action="store_true", help="precision/recall over a grid of thresholds instead")
    p.add_argument("--limit", type=int, default=0, help="only the first N frames of the split (0 = all)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    ds = load_landing(args.data, args.split, args.limit)
    if not len(ds):
        print(f"no frames in split {args.split!r} of {args.data}", file=sys.stderr)
        return 1
    methods = ["learned", "classical"] if args.method == "both" else [args.method]
    for method in methods:
        if args.sweep:
            for row in sweep(ds, method, args.weights, args.threads):
                print(json.dumps({"method": method, **row}))
            continue
        out = {"split": args.split, **run_method(ds, method, args.weights, args.threshold, args.threads)}
        if args.json:
            print(json.dumps(out))
        else:
            for k, v in out.items():
                print(f"{k:>17}: {v}")
    return 0
