"""`uavugv eval detector-sets`: the detector on many sets at once, each against #4's targets.

#4's targets hold on every freshly generated set, so the detector is judged per set: mAP@0.5 >= 0.99 and
mAP@0.5:0.95 >= 0.85 over every label. Each set is scored as `eval detector --split all` scores it (its JSON
figures are the same); the report gives every set's figures, how many sets meet each target, the mean and the
worst set, and draws OUT/sets.png (each set's two mAPs beside the targets). `--data` takes folders, recipe names
and @tags of `services/sim/recipes.toml` (default: @detector-test, the sets no detector has trained on).
`--against OLD.json` (an earlier report: other weights, or other options) sets each figure beside the old one.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from services.common.cli import unit_interval
from services.common.plots import save_figure
from services.common.sets import compare_sets
from services.detector.pairs_pass import PairsPass, add_pairs_options, pairs_pass

TARGETS = {"map50": 0.99, "map50_95": 0.85}  # issue #4 (the paper: 0.95 mAP@0.5)
KEPT = (
    "images",
    "boxes",
    "map50",
    "map50_95",
    "precision",
    "recall",
    "map50_unflagged",
    "map50_95_unflagged",
    "on_nothing",
)


def score_sets(folders: list[Path], options: dict[str, Any]) -> dict[str, Any]:
    """Every folder's `eval detector --split all` figures against the targets; `options`: run_eval's keywords, but
    `refine` a bool (the default second pass or none), so they go into the report as they are."""
    from services.detector.evaluate import run_eval
    from services.detector.refine import DEFAULT_REFINE

    kwargs = {**options, "refine": DEFAULT_REFINE if options["refine"] else None}
    if options.get("pairs"):  # the pair splitter's options as recorded (pairs_pass.py)
        kwargs["pairs"] = PairsPass(**{**options["pairs"], "weights": Path(options["pairs"]["weights"])})
    sets, weights = [], None
    for i, folder in enumerate(folders, 1):
        t0 = time.monotonic()
        r = run_eval(str(folder), split="all", **kwargs)
        entry: dict[str, Any] = {"data": str(folder), **{k: r[k] for k in KEPT if k in r}}
        entry["recall_by_group"] = {g: v["recall"] for g, v in r.get("groups", {}).items()}
        entry["meets"] = {k: bool(entry[k] >= v) for k, v in TARGETS.items()}
        entry["all_met"] = all(entry["meets"].values())
        sets.append(entry)
        print(f"[{i}/{len(folders)}] {folder.name}: mAP@0.5 {entry['map50']:.4f} mAP@0.5:0.95 {entry['map50_95']:.4f} "
              f"({entry['images']} images, {entry['boxes']} boxes, {_phantoms(entry['on_nothing'])}) {'both met' if entry['all_met'] else 'missed'} "
              f"in {time.monotonic() - t0:.0f} s", file=sys.stderr)  # fmt: skip
        weights = r["weights"]
    summary = {
        k: {"mean": round(sum(s[k] for s in sets) / len(sets), 4), "worst": min(s[k] for s in sets)}
        for k in TARGETS
        if sets
    }
    pooled = {  # boxes on nothing over every set, per confidence (eval detector's on_nothing)
        c: {k: sum(s["on_nothing"][c][k] for s in sets) for k in ("boxes", "images")}
        for c in (sets[0]["on_nothing"] if sets else {})
    }
    return {
        "weights": weights,
        "options": {k: v for k, v in options.items() if k != "weights"},
        "targets": TARGETS,
        "sets": sets,
        "summary": summary,
        "sets_meeting_all": sum(s["all_met"] for s in sets),
        "sets_meeting": {k: sum(s["meets"][k] for s in sets) for k in TARGETS},
        "on_nothing": pooled,
    }


def _phantoms(on_nothing: dict[str, dict[str, int]]) -> str:
    top = max(on_nothing, key=float)  # the highest confidence counted: the boxes a user would act on
    return f"{on_nothing[top]['boxes']} on nothing at >= {top}"


def against(report: dict[str, Any], old: dict[str, Any]) -> dict[str, Any]:
    """Each set's two mAPs now and in `old`, matched by folder name."""
    matched, _ = compare_sets(report["sets"], old.get("sets", []), lambda e: {k: e[k] for k in TARGETS})
    return {"weights": old.get("weights"), "options": old.get("options"), **matched}


def draw(report: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [Path(s["data"]).name for s in report["sets"]]
    old = report.get("against", {}).get("sets", {})
    fig, axes = plt.subplots(2, 1, figsize=(max(6, 0.6 * len(names)), 6), sharex=True)
    for ax, key, label in zip(axes, TARGETS, ("mAP@0.5", "mAP@0.5:0.95"), strict=True):
        vals = [s[key] for s in report["sets"]]
        ax.bar(range(len(names)), vals, color=["tab:green" if s["meets"][key] else "tab:red" for s in report["sets"]])
        xs = [i for i, n in enumerate(names) if n in old]
        if xs:
            ax.scatter(xs, [old[names[i]]["before"][key] for i in xs], marker="_", s=300, c="k", label="before")
        ax.axhline(TARGETS[key], color="k", ls="--", lw=1, label=f"target {TARGETS[key]}")
        ax.set_ylim(min(vals + [TARGETS[key]]) - 0.03, 1.0)
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel(label)
        ax.legend(fontsize=7, loc="lower right")
    opts = report["options"]
    extra = ", ".join(f"{k} {opts[k]}" for k in ("tta", "merge_iou") if opts.get(k))
    fig.suptitle(f"{Path(str(report['weights'])).name}{', ' + extra if extra else ''}: both targets on "
                 f"{report['sets_meeting_all']} of {len(names)} sets", fontsize=9)  # fmt: skip
    return save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="uavugv eval detector-sets", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--data", default="@detector-test", help="folders, recipe names or @tags, comma-separated")
    p.add_argument("--root", default="data", help="where recipe sets live (default: data)")
    p.add_argument("--weights", default=None, help=".onnx or .pt (default: the shipped ONNX model)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--refine", action=argparse.BooleanOptionalAction, default=True, help="the second pass (on)")
    p.add_argument("--tta", action="store_true", help="the first pass on the frame and its mirror")
    p.add_argument("--merge-iou", type=unit_interval, default=0.0, help="merge-NMS at this IoU (0: off)")
    add_pairs_options(p)
    p.add_argument("--out", default="runs/detector_sets", help="folder for sets.png")
    p.add_argument("--against", default=None, metavar="OLD.json", help="an earlier detector-sets report")
    p.add_argument("--json", action="store_true", help="print only the JSON object (always JSON)")
    a = p.parse_args(argv)
    from services.sim.recipes import resolve_sets

    try:
        folders = resolve_sets(a.data, Path(a.root))
        old = json.loads(Path(a.against).read_text()) if a.against else None
    except (ValueError, OSError) as exc:
        print(f"uavugv eval detector-sets: {exc}", file=sys.stderr)
        return 2
    if not folders:
        print(f"uavugv eval detector-sets: --data {a.data}: no sets", file=sys.stderr)
        return 2
    options = {
        "weights": a.weights,
        "imgsz": None,
        "backend": "auto",
        "threads": a.threads,
        "refine": a.refine,
        "tta": a.tta,
        "merge_iou": a.merge_iou,
        "pairs": None if (pairs := pairs_pass(a)) is None else pairs.record(),
    }
    report = score_sets(folders, options)
    if old is not None:
        report["against"] = against(report, old)
    report["plot"] = str(draw(report, Path(a.out) / "sets.png"))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
