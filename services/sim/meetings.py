"""`uavugv dataset meetings`: how many of a set's frames show two UGVs inside each other.

Before `--ugv-path-clear` the kinematic UGVs could drive through each other (footprints.py says why that matters).
This counts, per set, the frames whose labelled UGVs' footprint rectangles overlap (grown by `--margin`; 0, the
bodies themselves — scene sampling keeps 5 cm more, UGV_CLEAR_MARGIN_M), from the poses in frames.csv, and the
label rows and flagged rows (occluded or cut off) in those frames: what a figure read on the set owes to them.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from services.sim.footprints import overlap
from services.sim.recipes import resolve_sets


def count(folder: Path, margin: float = 0.0) -> dict[str, Any]:
    frames: dict[str, list[dict[str, str]]] = {}
    with (folder / "frames.csv").open(newline="") as f:
        for row in csv.DictReader(f):
            frames.setdefault(row["frame"], []).append(row)
    met = [rows for rows in frames.values() if _meet(rows, margin)]

    def flagged(rows: list[dict[str, str]]) -> int:
        return sum(r["occluded"] == "1" or r["cut_off"] == "1" for r in rows)

    every = [r for rows in frames.values() for r in rows]
    return {
        "data": str(folder),
        "frames": len(frames),  # frames with at least one labelled UGV
        "meeting_frames": len(met),
        "rows": len(every),
        "rows_in_meetings": sum(len(rows) for rows in met),
        "flagged": flagged(every),
        "flagged_in_meetings": sum(flagged(rows) for rows in met),
    }


def _meet(rows: list[dict[str, str]], margin: float) -> bool:
    poses = [np.array([[float(r["ugv_x"]), float(r["ugv_y"]), math.radians(float(r["ugv_yaw_deg"]))]]) for r in rows]
    return any(bool(overlap(a, b, margin=margin)[0]) for a, b in combinations(poses, 2))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv dataset meetings", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="folders, recipe names and @tags, comma-separated")
    p.add_argument("--root", default="data", help="where recipe sets live (default: data)")
    p.add_argument("--margin", type=float, default=0.0, help="metres added all round each footprint (0)")
    p.add_argument("--json", action="store_true", help="print only the JSON object")
    a = p.parse_args(argv)
    try:
        folders = resolve_sets(a.data, Path(a.root))
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    sets = [count(folder, a.margin) for folder in folders]
    totals = {k: sum(s[k] for s in sets) for k in sets[0] if k != "data"} if sets else {}
    if not a.json:
        for s in sets:
            print(f"{Path(s['data']).name}: {s['meeting_frames']} of {s['frames']} frames, {s['rows_in_meetings']} of "
                  f"{s['rows']} rows, {s['flagged_in_meetings']} of {s['flagged']} flagged rows", file=sys.stderr)  # fmt: skip
    print(json.dumps({"margin_m": a.margin, "sets": sets, "total": totals}))
    return 0
