"""`uavugv eval heading-sets`: one heading model on many sets at once, each against #5's targets, and pooled.

The targets hold per hidden set, so a model is judged by how many sets meet all three, and chosen by counts that
move less between training seeds than one set's max: the rows past 0.5 deg pooled over many sets, then the pooled
RMSE (`episodes_over_0.5`, per set and pooled, counts the scenes those rows come from). Every set is scored as
`eval heading --split all` scores it (its JSON figures are the same), its rows are written to OUT/NAME.csv (what
`eval heading --predictions` writes, so models can be averaged row by row later) and the pooled figures are
computed from those rows, also per kind of row (`pooled.groups`: overlap, hidden, border, plain; groups.py),
which names the scenes the tail comes from. `--data` takes folders, recipe names and @tags of
`services/sim/recipes.toml`; a set not made yet is named with the command that makes it. OUT/sets.png draws each
set's MAE, RMSE and max beside the targets. `--against OLD.json` (an earlier report, e.g. another model's or the
other `--second-pass` setting's) sets each figure beside the old one, per set by folder name and pooled, in the
JSON and on the figure (black ticks), so a change is read off one run rather than two tables.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from services.common.plots import save_figure
from services.common.sets import compare_sets
from services.heading.detector_adapter import pair_splitter, pair_threshold
from services.heading.eval import PREDICTION_COLUMNS, default_weights, evaluate, tail
from services.heading.model import Predictor
from services.heading.train import add_common_args, metrics
from services.sim.recipes import resolve_sets

# Issue #5's targets on hidden generated sets with detector boxes (the paper: 0.1506 / 0.1957 / 0.76).
TARGETS = {"mae_deg": 0.10, "rmse_deg": 0.13, "max_abs_deg": 0.5}
FIGURES = ("n", "missed", "mae_deg", "rmse_deg", "max_abs_deg", "over_deg", "p99_abs_deg")
EXTRA = ("extra", "extra_on_nothing")  # with detector boxes: eval.py


def meets(entry: dict[str, Any]) -> dict[str, bool]:
    return {k: bool(entry[k] <= v) for k, v in TARGETS.items()}


def read_rows(path: Path) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """A predictions CSV's errors, its `row` column (the frames.csv record each came from), and the group flags
    (groups.py) written after its fixed columns."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        names = list(reader.fieldnames or [])[len(PREDICTION_COLUMNS) :]
    err = np.array([float(r["error_deg"]) for r in rows], float)
    index = np.array([int(r["row"]) for r in rows], int)
    return err, index, {n: np.array([r[n] == "1" for r in rows], bool) for n in names}


def episodes_over(
    folder: Path, err: np.ndarray, index: np.ndarray, limit: float = TARGETS["max_abs_deg"]
) -> int | None:
    """How many of the set's driving episodes (the sim's 20-frame scenes) hold a row past `limit`, from the rows
    eval wrote (`index`: their frames.csv records). A scene that stands still puts the same error in every frame,
    so the row count weighs it up to 20 times; this count weighs each once. None for a set without episodes."""
    with (folder / "frames.csv").open(newline="") as f:
        episode = [r.get("episode") for r in csv.DictReader(f)]
    if not episode or episode[0] is None:
        return None
    return len({episode[i] for i in index[np.abs(err) > limit]})


def figures(err: np.ndarray) -> dict[str, Any]:
    """Table II's figures and the tail counts of a set of errors (the truth is the zero they are measured from)."""
    return {**metrics(err, np.zeros_like(err)), **tail(err)}


def pooled_groups(parts: list[tuple[np.ndarray, dict[str, np.ndarray]]]) -> dict[str, dict[str, Any]]:
    """Each group's rows from every set that flags it, pooled: which kind of scene the pooled tail comes from."""
    names = list(dict.fromkeys(n for _, flags in parts for n in flags))  # first seen first: row_groups' order
    return {n: figures(np.concatenate([err[flags[n]] for err, flags in parts if n in flags])) for n in names}


def score_sets(
    folders: list[Path],
    weights: Path,
    out: Path,
    boxes: str = "detector",
    detector_weights: str | None = None,
    fov_deg: float = 60.0,
    pitch_deg: float = 20.0,
    second_pass: bool = True,
) -> dict[str, Any]:
    predictor: Predictor | Path = weights if weights.suffix == ".pt" else Predictor.load(weights)
    sets, parts = [], []
    for i, folder in enumerate(folders, 1):
        t0 = time.monotonic()
        csv_path = out / f"{folder.name}.csv"
        report = evaluate(str(folder), predictor, ["all"], boxes, detector_weights, fov_deg, pitch_deg,
                          None, predictions=csv_path, second_pass=second_pass)  # fmt: skip
        entry = {"data": str(folder), **{k: report["all"][k] for k in FIGURES}}
        if "extra" in report["all"]:  # detector boxes only
            entry.update({k: report["all"][k] for k in EXTRA})
        err, index, flags = read_rows(csv_path)  # once: episodes here, the pooled figures below
        entry["episodes_over_0.5"] = episodes_over(folder, err, index)
        entry["meets"] = meets(entry)
        entry["all_met"] = all(entry["meets"].values())
        sets.append(entry)
        parts.append((err, flags))
        print(f"[{i}/{len(folders)}] {folder.name}: MAE {entry['mae_deg']:.4f} RMSE {entry['rmse_deg']:.4f} "
              f"max {entry['max_abs_deg']:.3f} ({entry['n']} rows, {entry['missed']} missed{_extra(entry)}{_episodes(entry)}) "
              f"{'all met' if entry['all_met'] else 'missed'} in {time.monotonic() - t0:.0f} s",
              file=sys.stderr)  # fmt: skip
    err = np.concatenate([e for e, _ in parts]) if parts else np.zeros(0)
    pooled = {**figures(err), "missed": sum(s["missed"] for s in sets)}
    if sets and all(s["episodes_over_0.5"] is not None for s in sets):
        pooled["episodes_over_0.5"] = sum(s["episodes_over_0.5"] for s in sets)
    if sets and all("extra" in s for s in sets):  # detector boxes
        pooled.update({k: sum(s[k] for s in sets) for k in EXTRA})
    pooled["groups"] = pooled_groups(parts)
    if pooled["groups"]:
        print("pooled rows past 0.5 deg by group: " + ", ".join(
            f"{name} {g['over_deg']['0.5']} of {g['n']} (max {g['max_abs_deg']:.3f})" for name, g in pooled["groups"].items()
        ), file=sys.stderr)  # fmt: skip
    return {
        "weights": str(weights),
        "boxes": boxes,
        "second_pass": second_pass if boxes == "detector" else None,
        "pairs": pair_splitter() if boxes == "detector" else None,  # the pair splitter the boxes went through
        "pairs_threshold": pair_threshold() if boxes == "detector" else None,
        "targets": TARGETS,
        "sets": sets,
        "pooled": pooled,
        "sets_meeting_all": sum(s["all_met"] for s in sets),
        "sets_meeting": {k: sum(s["meets"][k] for s in sets) for k in TARGETS},
        "predictions": str(out),
    }


def _extra(entry: dict[str, Any]) -> str:
    return f", {entry['extra']} extra ({entry['extra_on_nothing']} on nothing)" if "extra" in entry else ""


def _episodes(entry: dict[str, Any]) -> str:
    n = entry["episodes_over_0.5"]
    return "" if n is None else f", past 0.5 deg in {entry['over_deg']['0.5']} rows of {n} episodes"


COMPARED = ("mae_deg", "rmse_deg", "max_abs_deg")


def against(report: dict[str, Any], old: dict[str, Any]) -> dict[str, Any]:
    """Each figure now and in `old`, for the sets both reports hold (matched by folder name) and pooled."""

    def pick(entry: dict[str, Any]) -> dict[str, Any]:
        out = {**{k: entry[k] for k in COMPARED}, "over_0.5": entry["over_deg"]["0.5"]}
        return {**out, "episodes_over_0.5": entry.get("episodes_over_0.5")}  # None in reports from before it

    matched, same = compare_sets(report["sets"], old.get("sets", []), pick)
    out: dict[str, Any] = {
        "weights": old.get("weights"),
        "pairs": old.get("pairs"),
        "second_pass": old.get("second_pass"),
        **matched,
    }
    if "pooled" in old and same:  # pooled only over the same sets
        out["pooled"] = {"now": pick(report["pooled"]), "before": pick(old["pooled"])}
    return out


def _g(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def _pass(second_pass: bool | None) -> str:
    return "" if second_pass is None else f", second pass {'on' if second_pass else 'off'}"


def _pairs(pairs: str | None) -> str:
    """The splitter a report ran with, by its folder and name (every splitter's file is heading_pairs.pt)."""
    return f" + {Path(pairs).parent.name}/{Path(pairs).name}" if pairs else ""


def draw(report: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [Path(s["data"]).name for s in report["sets"]]
    fig, axes = plt.subplots(3, 1, figsize=(max(7, 0.45 * len(names)), 8), sharex=True)
    for ax, key, label in zip(axes, TARGETS, ("MAE", "RMSE", "max |error|"), strict=True):
        vals = [s[key] for s in report["sets"]]
        colours = ["tab:green" if s["meets"][key] else "tab:red" for s in report["sets"]]
        ax.bar(range(len(names)), vals, color=colours)
        old = report.get("against", {}).get("sets", {})
        xs = [i for i, n in enumerate(names) if n in old]
        if xs:
            was = report["against"]
            tick = (
                f"before: {Path(str(was.get('weights'))).name}{_pairs(was.get('pairs'))}{_pass(was.get('second_pass'))}"
            )
            ax.scatter(xs, [old[names[i]]["before"][key] for i in xs], marker="_", s=300, c="k", label=tick)
        ax.axhline(TARGETS[key], color="k", ls="--", lw=1, label=f"target {TARGETS[key]}")
        ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
        ax.set_ylabel(f"{label}, deg")
        ax.legend(fontsize=7)
    fig.suptitle(f"{Path(report['weights']).name}{_pairs(report.get('pairs'))}, {report['boxes']} boxes{_pass(report.get('second_pass'))}:\nall three targets on "
                 f"{report['sets_meeting_all']} of {len(names)} sets", fontsize=9)  # fmt: skip
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="uavugv eval heading-sets", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_common_args(p, many=True)
    p.set_defaults(data="@heading-heldout", boxes="detector")
    p.add_argument("--root", default="data", help="where recipe sets live (default: data)")
    p.add_argument("--weights", default=None, help="heading checkpoint (default: the shipped one the service runs)")
    p.add_argument("--out", default="runs/heading_sets", help="folder for each set's rows (CSV) and sets.png")
    p.add_argument("--against", default=None, metavar="OLD.json", help="an earlier heading-sets report to compare with")
    p.add_argument("--json", action="store_true", help="print only the JSON object (always JSON)")
    a = p.parse_args(argv)
    logging.basicConfig(level="WARNING")
    if a.boxes not in ("truth", "detector"):
        print(f"--boxes {a.boxes}: truth or detector", file=sys.stderr)
        return 2
    try:
        folders = resolve_sets(a.data, Path(a.root))
    except ValueError as exc:
        print(f"uavugv eval heading-sets: {exc}", file=sys.stderr)
        return 2
    try:
        old = json.loads(Path(a.against).read_text()) if a.against else None
    except (OSError, ValueError) as exc:
        print(f"uavugv eval heading-sets: --against {a.against}: {exc}", file=sys.stderr)
        return 2
    weights = Path(a.weights) if a.weights else default_weights()
    out = Path(a.out)
    report = score_sets(folders, weights, out, a.boxes, a.detector_weights, a.fov_deg, a.pitch_deg, a.second_pass)
    if old is not None:
        report["against"] = against(report, old)
        for name, c in report["against"]["sets"].items():
            print(f"{name}: " + ", ".join(f"{k} {_g(c['before'][k])} -> {_g(c['now'][k])}" for k in c["now"]),
                  file=sys.stderr)  # fmt: skip
    report["plot"] = str(draw(report, out / "sets.png"))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
