"""`uavugv bench heading`: the heading service's per-frame cost, model by model, on this CPU.

Each model runs inside `HeadingCore.update`, as the service runs it: a 640x640 grayscale frame with N boxes
drifting a pixel a frame (so the tracker keeps its IDs), `ann_ms` the model's part (box reading, crops, the
network; what the service reports in its status) and `update_ms` the whole update (tracker and smoothing too).
The models take turns in rounds, so a load change on a shared machine falls on all of them alike; compare them
as ratios within one run. Pixels are seeded noise: the cost does not depend on what the crops show.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from schemas.messages import Box, Detections, Header
from services.heading.core import SHIPPED, SHIPPED_CROP, SHIPPED_PAIRS, HeadingCore
from services.heading.settings import HeadingSettings

PAPER = SHIPPED.with_name("heading_paper.json")


def models(crop_weights: list[str]) -> dict[str, HeadingSettings]:
    """Label -> settings: the paper's ANN and the box model (no crops), then each crop checkpoint asked for, alone
    and (`crop+pairs:`, when a pair splitter ships) with the splitter in front of the tracker, as the service runs
    it: the splitter's cost is the difference of the two `update` figures."""
    out = {
        "paper": HeadingSettings(weights=str(PAPER), crop=False),
        "box": HeadingSettings(weights=str(SHIPPED), crop=False),
    }
    for w in crop_weights:
        if not Path(w).exists():
            raise SystemExit(f"bench heading: no crop checkpoint at {w}")
        out[f"crop:{w}"] = HeadingSettings(crop_weights=w, pairs=False)
        if SHIPPED_PAIRS.exists():
            out[f"crop+pairs:{w}"] = HeadingSettings(crop_weights=w)
    return out


def detections(seq: int, boxes: np.ndarray) -> Detections:
    return Detections(
        header=Header(stamp_ns=1_000_000_000 + seq * 33_333_333, seq=seq, source="bench"),
        frame_seq=seq,
        width=640,
        height=640,
        boxes=[Box(bbox_xyxy_px=(b[0], b[1], b[2], b[3]), confidence=0.9) for b in boxes.tolist()],
    )


def run(
    core: HeadingCore, image: np.ndarray, boxes: np.ndarray, start: int, frames: int
) -> tuple[list[float], list[float]]:
    ann: list[float] = []
    whole: list[float] = []
    for k in range(start, start + frames):
        drift = np.array([k % 40, 0, k % 40, 0], float)  # back and forth over 40 px, IoU stays high
        t0 = time.perf_counter()
        out = core.update(detections(k, boxes + drift), now_s=k / 30.0, image=image)
        whole.append((time.perf_counter() - t0) * 1000)
        ann.append(out.ann_ms)
    return ann, whole


def stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"p50_ms": round(float(np.percentile(a, 50)), 3), "p99_ms": round(float(np.percentile(a, 99)), 3)}


def bench(crop_weights: list[str], n_boxes: int, frames: int, rounds: int) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (640, 640), dtype=np.uint8)
    x = np.linspace(40, 480, n_boxes)
    boxes = np.c_[x, np.full(n_boxes, 300.0), x + 110, np.full(n_boxes, 370.0)]
    cores = {name: HeadingCore.from_settings(s) for name, s in models(crop_weights).items()}
    for core in cores.values():
        core.warm()  # load the crop model now: loading is not a per-frame cost
        run(core, image, boxes, 0, 10)  # tracks confirmed, first-call costs paid
    ann: dict[str, list[float]] = {k: [] for k in cores}
    whole: dict[str, list[float]] = {k: [] for k in cores}
    for r in range(rounds):
        for name, core in cores.items():
            a, w = run(core, image, boxes, 10 + r * frames, frames)
            ann[name] += a
            whole[name] += w
    results = {
        k: {
            "ann": stats(ann[k]),
            "update": stats(whole[k]),
            "crop_frames": cores[k].crop_used,
            "pairs_split": cores[k].pairs_split,
        }
        for k in cores
    }
    return {
        "frame": "640x640",
        "boxes": n_boxes,
        "frames_per_model": frames * rounds,
        "rounds": rounds,
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "cores": os.cpu_count(),
        "results": results,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv bench heading", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--crop-weights",
        default=str(SHIPPED_CROP),
        help="crop checkpoints to time, comma-separated (default: the shipped one)",
    )
    p.add_argument("--boxes", type=int, default=3, help="UGVs in each frame")
    p.add_argument("--frames", type=int, default=100, help="frames per model per round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--json", action="store_true", help="print only the JSON object (always JSON)")
    a = p.parse_args(argv)
    if a.boxes < 1 or a.frames < 1 or a.rounds < 1:
        raise SystemExit("bench heading: --boxes, --frames and --rounds must be at least 1")
    print(json.dumps(bench([w for w in a.crop_weights.split(",") if w], a.boxes, a.frames, a.rounds)))
    return 0
