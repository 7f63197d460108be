"""`uavugv bench sim --json`: frames generated per second by the simulated lab, per renderer and image size.

A generated frame is what `dataset generate` does per frame: step the scene, render C1 with the segmentation mask,
extract the boxes (with the occlusion check). `render_ms` is the bare pybullet getCameraImage call. The machine's
load average is printed beside the figures, since on a shared machine it dominates them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import msgspec


def measure(renderer: str, size: int, frames: int, seed: int = 1) -> dict[str, Any]:
    from services.sim.config import CameraConfig, WorldConfig
    from services.sim.world import World

    cfg = msgspec.structs.replace(WorldConfig(seed=seed, renderer=renderer),  # type: ignore[arg-type]
                                  c1=CameraConfig(width=size, height=size))  # fmt: skip
    with World(cfg) as w:
        if w.renderer != renderer:
            return {"error": f"renderer {renderer!r} not available (got {w.renderer!r})"}
        w.render("c1")  # warm-up: first-frame setup costs
        t0 = time.perf_counter()
        for i in range(frames):
            if i % 20 == 0:
                w.reset(seed=seed + i)
            w.step(0.2)
            w.render("c1")
        gen = (time.perf_counter() - t0) / frames
        t0 = time.perf_counter()
        for _ in range(frames):
            w._raw("c1")
        raw = (time.perf_counter() - t0) / frames
    return {"frames_per_s": round(1.0 / gen, 2), "ms_per_frame": round(gen * 1e3, 1), "render_ms": round(raw * 1e3, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv bench sim", description=__doc__)
    p.add_argument("--frames", type=int, default=20)
    p.add_argument("--sizes", default="320,640")
    p.add_argument("--renderers", default="egl,tiny")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    a = p.parse_args(argv)
    out: dict[str, Any] = {"frames": a.frames, "load_avg_1m_before": round(os.getloadavg()[0], 2)}
    for r in a.renderers.split(","):
        out[r] = {s: measure(r, int(s), a.frames) for s in a.sizes.split(",")}
    out["load_avg_1m_after"] = round(os.getloadavg()[0], 2)
    out["cpus"] = os.cpu_count()
    if a.json:
        print(json.dumps(out))
    else:
        for r in a.renderers.split(","):
            for s, v in out[r].items():
                print(f"{r:5s} {s:>4s}px  {v}", file=sys.stdout)
        print(f"load average {out['load_avg_1m_before']} -> {out['load_avg_1m_after']} on {out['cpus']} CPUs")
    return 0
