"""`uavugv study heading-seeds`: the paper's robustness study — the same model trained with many seeds.

Every run keeps the hyperparameters and changes only the seed (init and batch order); each is scored on the
fixed test split. All runs train together as members of one batched model (see model.py), which is what
makes 100 runs take minutes on two cores instead of an hour. Reported like the paper: MaxAE mean, 95% CI
(Student t), std and the share of runs below 1°, and MAE / RMSE mean ± CI.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from services.common.cli import positive_int
from services.heading.baseline import camera_for_dataset
from services.heading.dataset import load_rows
from services.heading.train import add_common_args, boxes_for, features_for, fit, metrics, resolve_config

PAPER = {
    "max_abs_deg": {"mean": 0.795, "ci95": 0.019, "std": 0.097},
    "share_max_below_1deg": 0.96,
    "mae_deg": {"mean": 0.119, "ci95": 0.003, "std": 0.014},
    "rmse_deg": {"mean": 0.162, "ci95": 0.003, "std": 0.013},
}


def summary(values: np.ndarray) -> dict[str, float]:
    from scipy import stats

    n = len(values)
    std = float(values.std(ddof=1)) if n > 1 else 0.0
    ci = float(stats.t.ppf(0.975, n - 1) * std / math.sqrt(n)) if n > 1 else float("nan")
    return {
        "mean": float(values.mean()),
        "ci95": ci,
        "std": std,
        "min": float(values.min()),
        "max": float(values.max()),
    }


def study(
    x: np.ndarray,
    y: np.ndarray,
    train_mask: np.ndarray,
    test_mask: np.ndarray,
    model: Any,
    train: Any,
    runs: int,
    seed0: int,
) -> tuple[dict[str, Any], np.ndarray]:
    predictor = fit(x[train_mask], y[train_mask], model, train, seeds=[seed0 + k for k in range(runs)])
    per_run = predictor.predict_members(x[test_mask])  # (K, N)
    scores = [metrics(p, y[test_mask]) for p in per_run]
    table = {k: np.array([s[k] for s in scores]) for k in ("max_abs_deg", "mae_deg", "rmse_deg")}
    result: dict[str, Any] = {k: summary(v) for k, v in table.items()}
    result["share_max_below_1deg"] = float(np.mean(table["max_abs_deg"] < 1.0))
    result["runs"] = runs
    result["n_test"] = int(test_mask.sum())
    return result, table["max_abs_deg"]


def histogram(path: Path, maxae: np.ndarray, stats_: dict[str, float]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.hist(maxae, bins=20, color="#4c72b0", alpha=0.85)
    m, ci = stats_["mean"], stats_["ci95"]
    ax.axvline(m, ls="--", c="k", lw=1, label=f"mean {m:.3f}° (95% CI ±{ci:.3f}°)")
    ax.axvspan(m - ci, m + ci, color="k", alpha=0.15)
    ax.set(xlabel="max abs error on the test set (°)", ylabel="runs", title=f"MaxAE over {len(maxae)} seeds")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    from services.heading.model import PRESETS

    p = argparse.ArgumentParser(prog="uavugv study heading-seeds", description=__doc__)
    add_common_args(p)
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--seed0", type=int, default=0, help="runs use seeds seed0 .. seed0+runs-1")
    p.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    p.add_argument("--out", default="runs/heading_seeds", help="folder for study.json and the histogram")
    for flag in ("features", "hidden", "lr", "batch", "schedule", "seed"):
        p.add_argument(
            f"--{flag}", default=None, type=float if flag == "lr" else int if flag in ("batch", "seed") else str
        )
    p.add_argument("--epochs", type=positive_int, default=None)
    p.add_argument("--standardise", action=argparse.BooleanOptionalAction, default=None)
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    model, train = resolve_config(args)
    rows = load_rows(args.data)
    camera = camera_for_dataset(args.data, int(rows.width[0]), int(rows.height[0]), args.fov_deg, args.pitch_deg)
    xyxy, matched = boxes_for(rows, args.data, train.boxes, args.detector_weights, args.second_pass)
    keep = rows.clean & matched
    x = features_for(rows, model, camera, xyxy)
    t0 = time.monotonic()
    result, maxae = study(
        x,
        rows.heading_deg,
        keep & (rows.split == "train"),
        keep & (rows.split == "test"),
        model,
        train,
        args.runs,
        args.seed0,
    )
    result.update(
        {
            "preset": args.preset,
            "model": asdict(model),
            "train": asdict(train),
            "seconds": round(time.monotonic() - t0, 1),
            "paper": PAPER,
            "data": args.data,
        }
    )
    out = Path(args.out)
    histogram(out / "maxae_hist.png", maxae, result["max_abs_deg"])
    (out / "study.json").write_text(json.dumps(result, indent=2))
    result["histogram"] = str(out / "maxae_hist.png")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
