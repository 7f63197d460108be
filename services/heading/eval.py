"""`uavugv eval heading`: the paper's Table II for a checkpoint, with the geometric baseline beside it.

Prints one JSON object: per evaluated split (`val`, `test` or `all`) the network's mse_deg2 / mae_deg /
rmse_deg / max_abs_deg / n, the baseline's under `baseline`, the rows left out (`occluded`, `cut_off`) and, with
detector boxes, the ground-truth UGVs no detection matched at IoU >= 0.5 (`missed`) and the detections that
matched no labelled UGV in the frames that have one (`extra`: duplicates, pieces, false positives; of them
`extra_on_nothing` touch no labelled UGV at all), the error per kind of row
(`groups`: overlapping, partly hidden, at the border, plain; see groups.py); with `--worst N`, the N rows with
the largest errors (`worst`); the rows over 0.25 / 0.5 / 1 deg (`over_deg`: the max target is a count of zero over
0.5, and the count says more than the max alone) and the 99th percentile (`p99_abs_deg`); with `--predictions
CSV`, every scored row (its split, its line in frames.csv, image, frame, truth, prediction, box, groups). It also
draws the paper's two figures for the first split: absolute error across the set, and predicted against true.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from services.heading.baseline import Camera, baseline_heading_deg, camera_for_dataset
from services.heading.core import SHIPPED, SHIPPED_CROP, crop_path
from services.heading.dataset import Rows, load_rows
from services.heading.detector_adapter import extra_detections, pair_splitter, pair_threshold
from services.heading.features import NEEDS_CAMERA, box_features
from services.heading.groups import group_table, row_groups
from services.heading.model import Predictor
from services.heading.settings import HeadingSettings
from services.heading.train import add_common_args, boxes_for, features_for, metrics

log = logging.getLogger("heading.eval")


def default_weights() -> Path:
    """What the heading service runs by default: the crop model when it ships, else the box model."""
    return crop_path(HeadingSettings()) or SHIPPED


def evaluate(
    data: str,
    predictor: Predictor | Path,
    splits: list[str],
    boxes: str = "truth",
    detector_weights: str | None = None,
    fov_deg: float = 60.0,
    pitch_deg: float = 20.0,
    plots: Path | None = None,
    worst: int = 0,
    refiner: Path | str | None = "model",
    predictions: Path | None = None,
    second_pass: bool = True,
) -> dict[str, Any]:
    """`refiner` (crop models): "model", the box refiner the checkpoint names (if any); None, no refiner; a path,
    that refiner instead. Only detector boxes are refined. `second_pass`: the detector's (detector_adapter.py)."""
    rows = load_rows(data)
    camera = camera_for_dataset(data, int(rows.width[0]), int(rows.height[0]), fov_deg, pitch_deg)
    xyxy, matched = boxes_for(rows, data, boxes, detector_weights, second_pass)
    extra = extra_detections(rows, data, detector_weights, second_pass) if boxes == "detector" else None
    model = None
    if not isinstance(predictor, Predictor):  # a crop model (crop.py): it reads each box's pixels from the images
        from services.heading.crop import load_crop
        from services.heading.ensemble import network_count
        from services.heading.refiner import load_refiner

        model = load_crop(predictor, camera, refiner=refiner == "model")
        if refiner not in (None, "model"):
            model.refiner = load_refiner(refiner)
        if boxes == "detector":  # as the service does: its detector boxes read through its refiner first
            xyxy = xyxy.copy()
            xyxy[matched] = model.read_rows(rows.take(matched), data, xyxy[matched])
    cams = row_cameras(rows, camera)
    if cams is None:
        baseline = baseline_heading_deg(xyxy, camera)
    else:  # a varied-pose dataset: every row has its own pitch and height, and calibrated users know them
        baseline = np.array([baseline_heading_deg(xyxy[i], c)[0] for i, c in enumerate(cams)])
    if isinstance(predictor, Predictor):
        x = features_for(rows, predictor.model, camera, xyxy)
        if cams is not None and predictor.model.features in NEEDS_CAMERA:
            f = predictor.model.features
            x = np.concatenate([box_features(xyxy[i], rows.width[i], rows.height[i], f, c) for i, c in enumerate(cams)])
        info: dict[str, Any] = {"features": predictor.model.features, "members": predictor.members}

        def predict(keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return predictor.predict(x[keep])
    else:
        assert model is not None
        crops = model.crops(rows, data, xyxy)
        # `members` counts box-model members (their spread is `mean_std_deg`); an averaged crop model's networks
        # are `crop_members` (ensemble.py)
        info = {"features": model.features, "members": 1, "model": "crop", "crop_members": network_count(model)}

        def predict(keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            model.cameras = None if cams is None else [cams[i] for i in np.flatnonzero(keep)]
            return model.predict(crops[keep], xyxy[keep], rows.take(keep)), np.zeros(int(keep.sum()))

    report: dict[str, Any] = {"data": data, "boxes": boxes, "camera": "per-row" if cams else "fixed", **info}
    report["second_pass"] = second_pass if boxes == "detector" else None
    report["pairs"] = pair_splitter() if boxes == "detector" else None  # the pair splitter the boxes went through
    report["pairs_threshold"] = pair_threshold() if boxes == "detector" else None
    refiner_used = model.refiner if model is not None and boxes == "detector" else None
    report["refiner"] = str(refiner_used.path) if refiner_used is not None else None
    groups = row_groups(rows, xyxy)
    scored = []
    for split in splits:
        in_split = np.ones(len(rows), bool) if split == "all" else rows.split == split
        keep = in_split & rows.clean & matched
        mean, std = predict(keep)
        true = rows.heading_deg[keep]
        entry: dict[str, Any] = metrics(mean, true)
        entry["baseline"] = metrics(baseline[keep], true)
        entry["occluded"] = int((in_split & rows.occluded).sum())
        entry["cut_off"] = int((in_split & rows.cut_off).sum())
        entry["missed"] = int((in_split & rows.clean & ~matched).sum())
        if extra is not None:
            counts = [extra[im] for im in set(rows.image[in_split].tolist())]
            entry["extra"], entry["extra_on_nothing"] = (sum(c[k] for c in counts) for k in (0, 1))
        entry["groups"] = group_table(groups, keep, mean - true)
        entry.update(tail(mean - true))
        if info["members"] > 1:
            err = np.abs(mean - true)
            entry["mean_std_deg"] = float(std.mean()) if std.size else float("nan")
            entry["within_2std"] = float(np.mean(err <= 2 * std)) if std.size else float("nan")
        if worst > 0:
            entry["worst"] = worst_rows(rows, xyxy, keep, mean, worst)
        report[split] = entry
        scored.append((split, keep, mean))
        if plots is not None and split == ("test" if "test" in splits else splits[0]):
            report["plots"] = draw(plots, split, mean, true)
    if predictions is not None:
        report["predictions"] = str(write_predictions(predictions, rows, xyxy, groups, scored))
    return report


TAIL_DEG = (0.25, 0.5, 1.0)


def tail(err: np.ndarray) -> dict[str, Any]:
    """How many rows lie past each of TAIL_DEG, and the 99th percentile of |error|."""
    e = np.abs(np.asarray(err, float))
    return {
        "over_deg": {str(t): int((e > t).sum()) for t in TAIL_DEG},
        "p99_abs_deg": float(np.percentile(e, 99)) if e.size else float("nan"),
    }


# The predictions CSV's fixed columns; the row groups' flags (groups.row_groups) follow them.
PREDICTION_COLUMNS = ("split", "row", "image", "frame", "true_deg", "pred_deg", "error_deg", "x1", "y1", "x2", "y2")


def write_predictions(
    path: Path, rows: Rows, xyxy: np.ndarray, groups: dict[str, np.ndarray], scored: list[tuple[str, Any, Any]]
) -> Path:
    """One CSV line per scored row and split: enough to average models, or to find a row's image again."""
    import csv

    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(groups)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow([*PREDICTION_COLUMNS, *names])
        for split, keep, pred in scored:
            for k, i in enumerate(np.flatnonzero(keep)):
                true = float(rows.heading_deg[i])
                box = [f"{v:.2f}" for v in xyxy[i]]
                flags = [int(groups[g][i]) for g in names]
                w.writerow(
                    [
                        split,
                        i,
                        rows.image[i],
                        rows.frame[i],
                        f"{true:.6f}",
                        f"{pred[k]:.6f}",
                        f"{pred[k] - true:.6f}",
                        *box,
                        *flags,
                    ]
                )
    return path


def worst_rows(rows: Rows, xyxy: np.ndarray, keep: np.ndarray, pred: np.ndarray, n: int) -> list[dict[str, Any]]:
    """The n rows with the largest errors, with what tells why: the box used against the true box (their IoU:
    a low one is a detector box that takes in a neighbour or misses part of the UGV), how much of the UGV is
    visible, and how far off it is."""
    from services.heading.tracker import iou_matrix

    idx = np.flatnonzero(keep)
    err = pred - rows.heading_deg[idx]
    out = []
    for k in np.argsort(-np.abs(err), kind="stable")[:n]:
        i = int(idx[k])
        row: dict[str, Any] = {
            "image": str(rows.image[i]),
            "error_deg": round(float(err[k]), 4),
            "true_deg": round(float(rows.heading_deg[i]), 4),
            "box": [round(float(v), 1) for v in xyxy[i]],
            "true_box": [round(float(v), 1) for v in rows.xyxy[i]],
            "iou": round(float(iou_matrix(xyxy[i : i + 1], rows.xyxy[i : i + 1])[0, 0]), 3),
        }
        for key in ("visible_frac", "distance_m"):
            if key in rows.extra:
                row[key] = round(float(rows.extra[key][i]), 4)
        out.append(row)
    return out


def row_cameras(rows: Rows, camera: Camera) -> list[Camera] | None:
    """One camera per row when the dataset's pose varies (frames.csv `pitch_deg`, `uav_z`), else None."""
    pitch, z = rows.extra.get("pitch_deg"), rows.extra.get("uav_z")
    if pitch is None or z is None or (np.ptp(pitch) < 1e-6 and np.ptp(z) < 1e-6):
        return None
    return [replace(camera, pitch_deg=float(p), height_m=float(h)) for p, h in zip(pitch, z, strict=True)]


def draw(out: Path, split: str, pred: np.ndarray, true: np.ndarray) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    err = np.abs(pred - true)
    paths = [out / f"abs_error_{split}.png", out / f"scatter_{split}.png"]
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(err, lw=0.8)
    if err.size:
        ax.axhline(err.max(), ls="--", c="r", lw=0.8, label=f"max {err.max():.2f}°")
        ax.legend()
    ax.set(xlabel=f"{split} sample", ylabel="|error| (°)", title="Absolute heading error")
    fig.tight_layout()
    fig.savefig(paths[0], dpi=120)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.scatter(true, pred, s=4)
    if true.size:
        lo, hi = float(min(true.min(), pred.min())), float(max(true.max(), pred.max()))
        ax.plot([lo, hi], [lo, hi], "k--", lw=0.8)
    ax.set(xlabel="true heading (°)", ylabel="predicted heading (°)", title="Predicted vs true")
    fig.tight_layout()
    fig.savefig(paths[1], dpi=120)
    plt.close(fig)
    return [str(p) for p in paths]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv eval heading", description=__doc__)
    add_common_args(p)
    p.add_argument(
        "--weights",
        default=None,
        help=f"checkpoint (default: what the service runs, the shipped {SHIPPED_CROP.name}, else {SHIPPED.name})",
    )
    p.add_argument("--split", choices=["test", "val", "all", "val+test"], default="val+test")
    p.add_argument("--plots", default="runs/heading_eval", help="folder for the PNGs ('' for none)")
    p.add_argument("--json", action="store_true", help="print only the JSON object (always JSON)")
    p.add_argument("--worst", type=int, default=0, help="list the N rows with the largest errors per split")
    p.add_argument("--predictions", default=None, help="CSV to write every scored row's prediction to")
    p.add_argument(
        "--refiner",
        default=None,
        help="box refiner for the detector boxes (default: the one the crop model names, if any; 'none': off)",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level="WARNING")
    weights = Path(args.weights) if args.weights else default_weights()
    predictor = weights if weights.suffix == ".pt" else Predictor.load(weights)
    splits = ["val", "test"] if args.split == "val+test" else [args.split]
    report = evaluate(
        args.data,
        predictor,
        splits,
        args.boxes or "truth",
        args.detector_weights,
        args.fov_deg,
        args.pitch_deg,
        Path(args.plots) if args.plots else None,
        args.worst,
        None if args.refiner == "none" else Path(args.refiner) if args.refiner else "model",
        Path(args.predictions) if args.predictions else None,
        args.second_pass,
    )
    report["weights"] = str(weights)
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
