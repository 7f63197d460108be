"""`uavugv dataset generate`: render a YOLO-layout dataset from the simulated lab, on every core.

Layout: images/{train,val,test}/NNNNNN.png (grayscale), labels/{split}/NNNNNN.txt (YOLO `class cx cy w h`,
normalised; tasks with YOLO labels only), frames.csv (the task's rows), mocap.csv (every body's pose per frame),
dataset.yaml (what YOLO tooling reads, plus the camera), meta.json (the options, the world config, the renderer).
Frame i is drawn with a generator seeded from (seed, i) and frames go to workers in whole split groups, so the
output depends on the seed and options only, not on the worker count. Split: 80/10/10 over the task's groups
(driving episodes for detection), by a permutation drawn from the seed.
"""

from __future__ import annotations

import argparse
import csv
import json
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import msgspec
import numpy as np
from tqdm import tqdm

from services.sim.config import CameraConfig, WorldConfig
from services.sim.tasks import TASKS, as_sample, load_task
from services.sim.tasks.detection import EPISODE_FRAMES, FPS

SPLITS = ("train", "val", "test")
BASE_COLUMNS = ("frame", "split", "image", "width", "height")
MOCAP_COLUMNS = ("frame", "timestamp_s", "body", "x", "y", "z", "qx", "qy", "qz", "qw")
PRESETS: dict[str, dict[str, Any]] = {
    # The paper's lab: the UAV stationary at one pose, 1-3 UGVs anywhere in view, 0-3 obstacles, moderate light.
    "paper": {},
    # What the detector trains on: more UGVs, varied UAV pose (the closed loop moves it), wider lighting.
    "detector": dict(uav_pose="varied", ugv_count=(1, 6), obstacle_count=(0, 4), light_gain=(0.5, 1.4),
                     light_gradient=0.4, noise_sigma=(0.0, 4.0), c1_pitch_deg=(10.0, 30.0)),
    "hard": dict(uav_pose="varied", ugv_count=(1, 6), obstacle_count=(0, 5), light_gain=(0.35, 1.4),
                 light_gradient=0.5, noise_sigma=(0.0, 6.0), c1_pitch_deg=(10.0, 35.0)),
    "dim": dict(light_gain=(0.3, 0.6), noise_sigma=(1.0, 5.0)),
}  # fmt: skip


UGV_PATH_CLEAR_S = 4.0  # the least time UGVs keep clear by default: a default detection episode


def default_ugv_path_clear(a: argparse.Namespace) -> float:
    """Without --ugv-path-clear, a detection set's UGVs keep clear of each other for a whole episode (at least 4 s):
    a set where one Husky drives through another shows views no lab can record. Sets drawn before the forty-third
    session used 0, which their recipes now name. The collision and landing tasks draw still scenes, nothing driving
    between frames, so a path kept clear ahead is never seen: 0 keeps their cards' sets."""
    if a.task != "detection":
        return 0.0
    frames = a.episode_frames if a.episode_frames is not None else EPISODE_FRAMES
    fps = a.fps if a.fps is not None else FPS
    return max(UGV_PATH_CLEAR_S, frames / fps)


def _range(text: str, kind: type = float) -> tuple[Any, Any]:
    lo, _, hi = text.partition("-")
    return kind(lo), kind(hi or lo)


def build_config(a: argparse.Namespace) -> WorldConfig:
    over: dict[str, Any] = dict(PRESETS[a.preset])
    if a.ugvs:
        over["ugv_count"] = _range(a.ugvs, int)
    if a.obstacles:
        over["obstacle_count"] = _range(a.obstacles, int)
    if a.light:
        over["light_gain"] = _range(a.light)
    if a.ugv_distance:
        lo, hi = _range(a.ugv_distance)
        if not 0 < lo <= hi:
            raise SystemExit(f"--ugv-distance {a.ugv_distance}: want 0 < LO <= HI metres")
        over["ugv_distance_m"] = (lo, hi)
    if a.ugv_pairs is not None:
        if not 0.0 <= a.ugv_pairs <= 1.0:
            raise SystemExit(f"--ugv-pairs {a.ugv_pairs}: want a share between 0 and 1")
        over["ugv_pair_share"] = a.ugv_pairs
    if a.obstacle_screens is not None:
        if not 0.0 <= a.obstacle_screens <= 1.0:
            raise SystemExit(f"--obstacle-screens {a.obstacle_screens}: want a share between 0 and 1")
        over["obstacle_screen_share"] = a.obstacle_screens
    clear_s = a.ugv_path_clear if a.ugv_path_clear is not None else default_ugv_path_clear(a)
    if clear_s < 0:
        raise SystemExit(f"--ugv-path-clear {a.ugv_path_clear}: want seconds >= 0")
    over["ugv_path_clear_s"] = clear_s
    if a.uav_pose:
        over["uav_pose"] = a.uav_pose
    if a.pitch_range:
        over["c1_pitch_deg"] = _range(a.pitch_range)
    if a.amodal:
        over["amodal_boxes"] = True
    base = WorldConfig()
    c1 = msgspec.structs.replace(
        base.c1,
        width=a.imgsz,
        height=a.imgsz,
        fov_deg=a.fov,
        pitch_deg=a.pitch if a.pitch is not None else base.c1.pitch_deg,
    )
    x, y, z, yaw = base.uav_start
    start = (x, y, a.uav_height if a.uav_height is not None else z, a.uav_yaw if a.uav_yaw is not None else yaw)
    cfg = msgspec.structs.replace(base, seed=a.seed, renderer=a.renderer, c1=c1, uav_start=start, **over)
    if cfg.ugv_count[1] > cfg.max_ugvs:
        cfg = msgspec.structs.replace(cfg, max_ugvs=cfg.ugv_count[1])
    return cfg


def assign_splits(groups: list[int], seed: int) -> dict[int, str]:
    uniq = sorted(set(groups))
    order = np.random.default_rng([seed, 99]).permutation(len(uniq))
    n_train, n_val = round(0.8 * len(uniq)), round(0.9 * len(uniq))
    return {
        g: SPLITS[0] if r < n_train else SPLITS[1] if r < n_val else SPLITS[2] for g, r in zip(uniq, order, strict=True)
    }


_STATE: dict[str, Any] = {}


def _init(cfg_json: bytes, task: str, opts: dict[str, Any], seed: int, frames: int, out: str, lp: int) -> None:
    if lp:
        os.environ["LP_NUM_THREADS"] = str(lp)  # llvmpipe threads per worker: one per core in all
    from services.sim.world import World

    t = load_task(task)
    for k, v in opts.items():
        if v is not None and hasattr(t, k):
            setattr(t, k, v)
    if hasattr(t, "setup"):
        t.setup(seed, frames)
    world = World(t.world_config(msgspec.json.decode(cfg_json, type=WorldConfig)))
    _STATE.update(world=world, task=t, seed=seed, out=Path(out))


def _run(chunk: list[tuple[int, str]]) -> list[tuple[int, list[dict[str, Any]], list[list[Any]]]]:
    world, task, seed, out = _STATE["world"], _STATE["task"], _STATE["seed"], _STATE["out"]
    results = []
    for index, split in chunk:
        sample = as_sample(task.sample(world, np.random.default_rng([seed, index]), index))
        rel = f"images/{split}/{index:06d}.png"
        cv2.imwrite(str(out / rel), sample.image)
        if sample.yolo is not None:
            lines = "".join(f"{c} {x:.6f} {y:.6f} {w:.6f} {h:.6f}\n" for c, x, y, w, h in sample.yolo)
            (out / f"labels/{split}/{index:06d}.txt").write_text(lines)
        h, w = sample.image.shape[:2]
        rows = [{"frame": index, "split": split, "image": rel, "width": w, "height": h, **r} for r in sample.rows]
        stamp = round(index / float(getattr(task, "fps", 10.0)), 4)
        mocap = [[index, stamp, p.body, *[round(v, 6) for v in p.position_m], *[round(v, 7) for v in p.orientation_xyzw]]
                 for p in world.poses()]  # fmt: skip
        results.append((index, rows, mocap))
    return results


def _renderer() -> str:
    return str(_STATE["world"].renderer)


def _chunks(frames: int, groups: list[int], splits: dict[int, str], size: int) -> list[list[tuple[int, str]]]:
    out: list[list[tuple[int, str]]] = []
    cur: list[tuple[int, str]] = []
    for i in range(frames):
        if cur and len(cur) >= size and groups[i] != groups[i - 1]:
            out.append(cur)
            cur = []
        cur.append((i, splits[groups[i]]))
    return out + ([cur] if cur else [])


def generate(
    out: Path,
    frames: int,
    seed: int,
    cfg: WorldConfig,
    task_name: str = "detection",
    workers: int = 2,
    task_opts: dict[str, Any] | None = None,
    progress: bool = True,
    chunk_frames: int = 20,
) -> dict[str, Any]:
    """Write the dataset; returns the summary also stored in meta.json. Workers take chunks of about
    `chunk_frames` frames, cut only between split groups."""
    opts = task_opts or {}
    probe = load_task(task_name)
    for k, v in opts.items():
        if v is not None and hasattr(probe, k):
            setattr(probe, k, v)
    if hasattr(probe, "setup"):
        probe.setup(seed, frames)
    groups = [probe.group(i) if hasattr(probe, "group") else i for i in range(frames)]
    splits = assign_splits(groups, seed)
    for s in SPLITS:
        (out / "images" / s).mkdir(parents=True, exist_ok=True)
        (out / "labels" / s).mkdir(parents=True, exist_ok=True)
    chunks = _chunks(frames, groups, splits, size=chunk_frames)
    wcfg = probe.world_config(cfg)
    yaml_text = probe.dataset_yaml(str(out.resolve()), wcfg) if hasattr(probe, "dataset_yaml") else None
    if yaml_text is None:
        yaml_text = (
            f"path: {out.resolve()}\ntrain: images/train\nval: images/val\ntest: images/test\nnc: 0\nnames: []\n"
        )
    (out / "dataset.yaml").write_text(yaml_text)
    (out / "meta.json").unlink(missing_ok=True)  # meta.json appears when the dataset is complete
    init = (msgspec.json.encode(cfg), task_name, opts, seed, frames, str(out), 1 if workers > 1 else 0)
    t0 = time.monotonic()
    n_rows = 0
    bar = tqdm(total=frames, desc=f"generate {task_name}", unit="frame", disable=not progress, file=sys.stderr)
    # frames.csv and mocap.csv grow chunk by chunk, in frame order: a partial dataset is usable while it grows.
    with (out / "frames.csv").open("w", newline="") as f_rows, (out / "mocap.csv").open("w", newline="") as f_moc:
        wr = csv.DictWriter(f_rows, fieldnames=list(BASE_COLUMNS) + list(probe.columns), extrasaction="ignore")
        wr.writeheader()
        wm = csv.writer(f_moc)
        wm.writerow(MOCAP_COLUMNS)

        def take(res: list[tuple[int, list[dict[str, Any]], list[list[Any]]]]) -> None:
            nonlocal n_rows
            for _, rows, mocap in res:
                wr.writerows(rows)
                wm.writerows(mocap)
                n_rows += len(rows)
            f_rows.flush()
            f_moc.flush()
            bar.update(len(res))

        if workers <= 1:
            _init(*init)
            for ch in chunks:
                take(_run(ch))
            renderer = _STATE["world"].renderer
            _STATE.pop("world").close()
        else:
            with mp.get_context("spawn").Pool(workers, initializer=_init, initargs=init) as pool:
                for res in pool.imap(_run, chunks):
                    take(res)
                renderer = pool.apply(_renderer)
    bar.close()
    elapsed = time.monotonic() - t0
    counts = {s: sum(1 for g in groups if splits[g] == s) for s in SPLITS}
    summary = {
        "task": task_name, "frames": frames, "seed": seed, "splits": counts,
        "rows": n_rows, "renderer": renderer, "workers": workers,
        "seconds": round(elapsed, 1), "frames_per_s": round(frames / max(elapsed, 1e-9), 2),
        "config": msgspec.to_builtins(cfg), "task_options": opts,
    }  # fmt: skip
    meta = {k: v for k, v in summary.items() if k not in ("seconds", "frames_per_s", "workers")}
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")  # no timings: identical per seed
    return summary


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="uavugv dataset generate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--frames", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--task", default="detection", choices=sorted(TASKS))
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="default: paper (the paper's lab)")
    p.add_argument("--imgsz", type=int, default=CameraConfig().width, help="C1 width = height, pixels")
    p.add_argument("--fov", type=float, default=CameraConfig().fov_deg, help="C1 vertical field of view, degrees")
    p.add_argument("--pitch", type=float, default=None, help="C1 pitch down, degrees (fixed pose)")
    p.add_argument("--pitch-range", default=None, metavar="LO-HI", help="C1 pitch range (varied pose)")
    p.add_argument("--uav-pose", choices=["fixed", "varied"], default=None)
    p.add_argument("--uav-height", type=float, default=None, help="UAV altitude for the fixed pose, m")
    p.add_argument("--uav-yaw", type=float, default=None, help="UAV yaw for the fixed pose, degrees")
    p.add_argument("--ugvs", default=None, metavar="LO-HI", help="UGV count range, e.g. 1-3")
    p.add_argument("--obstacles", default=None, metavar="LO-HI", help="obstacle count range, e.g. 0-3")
    p.add_argument("--light", default=None, metavar="LO-HI", help="brightness gain range, e.g. 0.75-1.25")
    p.add_argument(
        "--ugv-distance",
        default=None,
        metavar="LO-HI",
        help="UGV ground distance from the camera, m (default 1.5-10; never nearer than the view's bottom edge + 0.3)",
    )
    p.add_argument(
        "--ugv-pairs",
        type=float,
        default=None,
        metavar="SHARE",
        help="share of UGVs (after the first) that drive in formation with another, one behind the other (0)",
    )
    p.add_argument(
        "--obstacle-screens",
        type=float,
        default=None,
        metavar="SHARE",
        help="share of obstacles placed in front of a UGV on the camera's line of sight, hiding part of it (0)",
    )
    p.add_argument(
        "--ugv-path-clear",
        type=float,
        default=None,
        metavar="SECONDS",
        help="UGVs keep their footprints clear of each other for this long (default: the detection episode, "
        "episode-frames / fps, at least 4 s; 0: they may drive through each other, as every set drawn before the "
        "forty-third session did; the still scenes of the collision and landing tasks: 0)",
    )
    p.add_argument(
        "--amodal",
        action="store_true",
        help="detection: label each UGV with the box it would have with nothing in front (visible box kept as vx1..vy2)",
    )
    p.add_argument("--renderer", default="auto", choices=["auto", "egl", "tiny"])
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--episode-frames", type=int, default=None, help="detection: frames per driving episode (20)")
    p.add_argument("--fps", type=float, default=None, help="detection: frame rate within an episode (5)")
    p.add_argument(
        "--kinds",
        default=None,
        help="landing: the frame kinds to cycle through, comma-separated (default: the task's 60%%-positive cycle)",
    )
    p.add_argument(
        "--open-share",
        type=float,
        default=None,
        help="collision: share of free frames with no obstacle at all, an open floor (default 0)",
    )
    p.add_argument(
        "--ugv-below-share",
        type=float,
        default=None,
        help="collision: share of free frames with a parked UGV straight ahead, below the UAV's path (default 0)",
    )
    p.add_argument(
        "--aligned-floor-share",
        type=float,
        default=None,
        help="collision: share of frames over a lined floor, the UAV facing along its lines (default 0)",
    )
    p.add_argument("--force", action="store_true", help="write into a folder that already holds a dataset")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    out = Path(a.out)
    if (out / "frames.csv").exists() and not a.force:
        print(f"{out} already holds a dataset (frames.csv); pass --force to overwrite", file=sys.stderr)
        return 2
    if a.frames < 1:
        print("--frames must be at least 1", file=sys.stderr)
        return 2
    cfg = build_config(a)
    opts: dict[str, Any] = {"episode_frames": a.episode_frames, "fps": a.fps}
    if a.kinds:
        if a.task != "landing":
            print("--kinds applies to --task landing only", file=sys.stderr)
            return 2
        from services.sim.tasks.landing import check_kinds

        try:
            opts["kinds"] = check_kinds(tuple(k.strip() for k in a.kinds.split(",") if k.strip()))
        except ValueError as exc:
            print(f"--kinds: {exc}", file=sys.stderr)
            return 2
    for name in ("open_share", "ugv_below_share", "aligned_floor_share"):  # the collision task's draw shares
        share = getattr(a, name)
        if share is None:
            continue
        if a.task != "collision" or not 0.0 <= share <= 1.0:
            print(f"--{name.replace('_', '-')}: a share in [0, 1], for --task collision only", file=sys.stderr)
            return 2
        opts[name] = share
    summary = generate(out, a.frames, a.seed, cfg, a.task, a.workers, opts, progress=not a.quiet)
    print(json.dumps({k: v for k, v in summary.items() if k not in ("config", "task_options")}))
    return 0
