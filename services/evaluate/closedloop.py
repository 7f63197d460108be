"""Closed-loop evaluation: randomised trials in the simulated lab, the controller flying the UAV from its inputs.

    uavugv eval closed-loop --trials N --seed S [--transport inproc] [--json] [--out DIR]

inproc composes the perception stack (services/evaluate/inputs.py) and the controller's core in one process and
steps the world in lockstep with the commands, so a run replays exactly from its seed on any machine.

A trial succeeds by the paper's criterion: the sequence completed without intervention — touched down on a pad,
no collision, no abort, no failsafe hover — and the true heading error of the target below `--align-ok-deg` (1°)
for most (`--most`, 0.5) of the approach frames in which the target is fully in C1's view. Rendering is the
camera, so frame-to-command time counts perception and control only.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shlex
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from services.controller.core import Controller
from services.controller.settings import ControllerSettings
from services.evaluate.inputs import Stack, geometric_boxes, iou

log = logging.getLogger("closedloop")
PAD_HALF_M = 0.25


@dataclass(frozen=True)
class TrialConfig:
    fps: float = 10.0
    c1_size: int = 320
    c2_size: int = 320  # PadNet's training C2 (data/land_s1: 320x320); at 160 its confidence on a pad was lower
    max_time_s: float = 45.0
    ugv_speed_mps: tuple[float, float] = (0.1, 0.4)
    ugv_count: tuple[int, int] = (1, 3)
    obstacle_count: tuple[int, int] = (0, 3)
    start_xy_m: float = 2.0  # UAV start x, y uniform in ±this; yaw uniform
    align_ok_deg: float = 1.0
    most: float = 0.5
    renderer: str = "auto"
    render: str = "auto"  # auto: only for the inputs a model reads; always; (truth from geometry otherwise)


@dataclass
class Trial:
    seed: int
    ugvs: int
    obstacles: int
    outcome: str = "timeout"  # landed | missed_pad | collision | abort | timeout
    success: bool = False
    landed: bool = False
    collision: str = ""
    hovers: int = 0
    approach_frames: int = 0
    share_ok: float = 0.0
    mae_deg: float = float("nan")
    max_deg: float = float("nan")
    time_s: float = 0.0
    landing_offset_m: float = float("nan")
    trace: dict[str, list[float]] = field(default_factory=dict, repr=False)
    states: list[str] = field(default_factory=list, repr=False)
    errors: list[float] = field(default_factory=list, repr=False)
    latency_ms: list[float] = field(default_factory=list, repr=False)


def world_config(tc: TrialConfig, seed: int) -> Any:
    """The lab the trials fly in: one world, a scene drawn per trial."""
    from services.sim.config import CameraConfig, WorldConfig, default_c2

    c2 = msgspec.structs.replace(default_c2(), width=tc.c2_size, height=tc.c2_size)
    return WorldConfig(
        seed=seed,
        renderer=tc.renderer,
        c1=CameraConfig(width=tc.c1_size, height=tc.c1_size),
        c2=c2,  # type: ignore[arg-type]
        ugv_speed_mps=tc.ugv_speed_mps,
        ugv_count=tc.ugv_count,
        obstacle_count=tc.obstacle_count,
        obstacle_path_clear_s=tc.max_time_s,  # no UGV drives through an obstacle within a trial
        ugv_path_clear_s=tc.max_time_s,  # nor through another UGV
    )


def make_world(tc: TrialConfig, seed: int) -> Any:
    from services.sim.world import World

    return World(world_config(tc, seed))


def new_scene(world: Any, tc: TrialConfig, seed: int) -> Any:
    from services.sim.scene import sample_scene

    rng = np.random.default_rng([seed, 99])
    x, y = (float(v) for v in rng.uniform(-tc.start_xy_m, tc.start_xy_m, 2))
    yaw = float(rng.uniform(-180.0, 180.0))
    z = world.config.uav_start[2]
    cfg = msgspec.structs.replace(world.config, uav_start=(x, y, z, yaw))
    return world.reset(scene=sample_scene(cfg, np.random.default_rng([seed, 1]), seed))


def _c2_may_see_a_pad(world: Any) -> bool:
    """C2 is rendered only when a UGV is within reach of its view (a saving: it sees floor otherwise)."""
    cam = world.config.c2
    reach = max(0.2, world.uav.z - 0.4) * math.tan(math.radians(cam.fov_deg) / 2.0) * math.sqrt(2.0) + 0.8
    return any(t.distance_m < reach for t in world.truth())


def _camera(world: Any, camera: str, render: bool) -> tuple[Any, list[Any]]:
    """A rendered image with its mask boxes, or (no image, boxes from projected geometry) when no model looks."""
    if render:
        image, boxes = world.render(camera)
        return image, boxes
    return None, geometric_boxes(world, camera)


def _target_name(cmd: Any, est: Any, dets: list[Any]) -> str | None:
    if cmd.target_id is None:
        return None
    tgt = next((t for t in est.targets if t.track_id == cmd.target_id), None)
    if tgt is None:
        return None
    best = max(dets, key=lambda d: iou(d.xyxy, tgt.bbox_xyxy_px), default=None)
    return best.truth if best is not None and iou(best.xyxy, tgt.bbox_xyxy_px) > 0.5 else None


def _touchdown(world: Any) -> tuple[bool, float]:
    """On a pad? (the UAV's centre within the pad's square, in the UGV's frame), and the offset in metres."""
    s = world.uav
    best = (False, float("inf"))
    for t in world.truth():
        c, sn = math.cos(math.radians(t.yaw_deg)), math.sin(math.radians(t.yaw_deg))
        dx, dy = s.x - t.x, s.y - t.y
        lx, ly = c * dx + sn * dy, -sn * dx + c * dy
        off = math.hypot(lx, ly)
        if off < best[1]:
            best = (max(abs(lx), abs(ly)) <= PAD_HALF_M, off)
    return best


def run_trial(
    world: Any, stack: Stack, settings: ControllerSettings, tc: TrialConfig, seed: int, link: Any | None = None
) -> Trial:
    """One trial. `link` (a zenoh_loop.ZenohController) puts the controller in its own process over Zenoh."""
    scene = new_scene(world, tc, seed)
    trial = Trial(seed=seed, ugvs=len(scene.ugvs), obstacles=len(scene.obstacles))
    ctl = Controller(settings, now_s=0.0)
    stack.reset(seed)
    if link is not None:
        link.new_trial()
    dt = 1.0 / tc.fps
    tr: dict[str, list[float]] = {k: [] for k in ("t", "err_true", "err_pred", "dist", "z", "vx", "yaw_rate")}
    last_state = ""
    for k in range(int(tc.max_time_s / dt)):
        now = k * dt
        image, boxes = _camera(world, "c1", tc.render == "always" or stack.needs_image("c1"))
        t0 = time.perf_counter()
        est, risk, dets = stack.c1(world, image, boxes, k, now)
        t_c1 = time.perf_counter() - t0
        render2 = tc.render == "always" or stack.needs_image("c2")
        img2, boxes2 = _camera(world, "c2", render2) if _c2_may_see_a_pad(world) else (None, [])
        t1 = time.perf_counter()
        landing = stack.c2(world, img2, boxes2, k)
        if link is None:
            cmd = ctl.update(now, est, risk, landing)
            trial.latency_ms.append((t_c1 + time.perf_counter() - t1) * 1000.0)
        else:
            t_c2 = time.perf_counter() - t1
            cmd, exchange_s = link.decide(now, est, risk, landing, k)
            trial.latency_ms.append((t_c1 + t_c2 + exchange_s) * 1000.0)
        name = _target_name(cmd, est, dets)
        truth = {t.name: t for t in world.truth()}
        in_view = {b.name: b for b in boxes if b.kind == "ugv" and not b.cut_off}
        err = truth[name].rel_heading_deg if name in truth and name in in_view else float("nan")
        if cmd.state == "approach" and not math.isnan(err):
            trial.errors.append(abs(err))
        if cmd.state == "hover" and last_state != "hover":
            trial.hovers += 1
        last_state = cmd.state
        for key, v in (
            ("t", now),
            ("err_true", err),
            ("dist", truth[name].distance_m if name in truth else math.nan),
            ("err_pred", cmd.heading_error_deg if cmd.heading_error_deg is not None else math.nan),
            ("z", world.uav.z),
            ("vx", cmd.vx_mps),
            ("yaw_rate", cmd.yaw_rate_radps),
        ):
            tr[key].append(float(v))
        trial.states.append(cmd.state)
        if cmd.state == "abort":
            trial.outcome = "abort"
            break
        world.apply_command(cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps)
        world.step(dt)
        hit = [c for c in world.collisions(0.0) if c.distance_m <= 0.0]
        if hit:
            names = {c.body for c in hit}
            on_pad, off = _touchdown(world)
            if (
                any(n.startswith("obstacle") for n in names)
                or cmd.state not in ("land", "landed")
                and (names - {"floor"})
            ):
                trial.outcome, trial.collision = "collision", ",".join(sorted(names))
            elif on_pad and names & {f"pad{i}" for i in range(8)}:
                trial.outcome, trial.landed, trial.landing_offset_m = "landed", True, off
            else:
                trial.outcome, trial.landing_offset_m = "missed_pad", off
            break
        if cmd.state == "landed":
            on_pad, off = _touchdown(world)
            trial.outcome, trial.landing_offset_m = "missed_pad", off  # told landed but nothing touched
            break
    trial.time_s = len(tr["t"]) * dt
    trial.trace = tr
    e = np.asarray(trial.errors)
    trial.approach_frames = int(e.size)
    if e.size:
        trial.share_ok = float((e < tc.align_ok_deg).mean())
        trial.mae_deg, trial.max_deg = float(e.mean()), float(e.max())
    # With no scored approach frame (the UGV drove under the UAV, or was only ever seen cut off) the alignment
    # criterion is vacuous: such trials count on landing alone, and the summary says how many there were.
    aligned = trial.share_ok > tc.most or trial.approach_frames == 0
    trial.success = trial.landed and trial.hovers == 0 and trial.outcome == "landed" and aligned
    return trial


_W: dict[str, Any] = {}  # a worker process's world, stack and settings (--workers)


def _worker_init(tc: TrialConfig, stack_kw: dict[str, Any], settings: ControllerSettings, world_seed: int) -> None:
    logging.basicConfig(level="WARNING")  # the world's seed draws its floor textures: the same as one process's
    _W.update(world=make_world(tc, world_seed), stack=Stack(**stack_kw), settings=settings, tc=tc)


def _worker_trial(seed: int) -> tuple[Trial, list[float], list[int]]:
    stack: Stack = _W["stack"]
    n_det, crop = len(stack.det_ms), list(stack.heading_crop_frames)
    trial = run_trial(_W["world"], stack, _W["settings"], _W["tc"], seed)
    frames = [a - b for a, b in zip(stack.heading_crop_frames, crop, strict=True)]
    return trial, stack.det_ms[n_det:], frames


def run_parallel(
    stack: Stack,
    stack_kw: dict[str, Any],
    settings: ControllerSettings,
    tc: TrialConfig,
    seeds: list[int],
    workers: int,
    world_seed: int,
) -> Any:
    """Trials in `workers` processes (each its own world and models), yielded in seed order; the per-frame
    detector times and crop counts land in `stack`, so the summary is the same as one process would give."""
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(workers, _worker_init, (tc, stack_kw, settings, world_seed)) as pool:
        for trial, det_ms, crop in pool.imap(_worker_trial, seeds):
            stack.det_ms.extend(det_ms)
            stack.heading_crop_frames[0] += crop[0]
            stack.heading_crop_frames[1] += crop[1]
            yield trial


def summarise(
    trials: list[Trial], stack: Stack, tc: TrialConfig, wall_s: float, transport: str = "inproc"
) -> dict[str, Any]:
    errs = np.concatenate([np.asarray(t.errors) for t in trials]) if trials else np.zeros(0)
    lat = np.concatenate([np.asarray(t.latency_ms) for t in trials]) if trials else np.zeros(0)
    det = np.asarray(stack.det_ms)
    n = len(trials)

    def pct(a: np.ndarray, q: float) -> float | None:
        return round(float(np.percentile(a, q)), 3) if a.size else None

    outcomes: dict[str, int] = {}
    for t in trials:
        outcomes[t.outcome] = outcomes.get(t.outcome, 0) + 1
    return {
        "trials": n,
        "success_rate": round(sum(t.success for t in trials) / n, 4) if n else 0.0,
        "alignment_mae_deg": round(float(errs.mean()), 4) if errs.size else None,
        "alignment_max_deg": round(float(errs.max()), 4) if errs.size else None,
        "approach_share_below_deg": round(float(np.mean([t.share_ok for t in trials])), 4) if n else None,
        "landing_success_rate": round(sum(t.landed for t in trials) / n, 4) if n else 0.0,
        "trials_without_approach": sum(t.approach_frames == 0 for t in trials),
        "collisions": sum(t.outcome == "collision" for t in trials),
        "aborts": sum(t.outcome == "abort" for t in trials),
        "failsafe_hovers": sum(t.hovers for t in trials),
        "outcomes": outcomes,
        "mean_time_to_land_s": round(float(np.mean([t.time_s for t in trials if t.landed])), 2)
        if any(t.landed for t in trials)
        else None,
        "frame_to_command_ms_p50": pct(lat, 50),
        "frame_to_command_ms_p99": pct(lat, 99),
        "detector_ms_p50": pct(det, 50),
        "inputs": dict(stack.sources),
        "weights": dict(stack.weights),
        "input_notes": dict(stack.notes),
        "heading_crop_frames": {"crop": stack.heading_crop_frames[0], "box_fallback": stack.heading_crop_frames[1]}
        if stack.heading_crop_frames != [0, 0]
        else None,
        "transport": transport,
        "heading_noise_deg": stack.heading_noise_deg,
        "heading_settings": dict(stack.heading_settings) if stack.sources["heading"] == "model" else None,
        "trial_config": asdict(tc),
        "wall_s": round(wall_s, 1),
    }


def worst(trials: list[Trial]) -> Trial:
    return min(trials, key=lambda t: (t.success, t.landed, -(t.max_deg if not math.isnan(t.max_deg) else 1e9)))


def parse_args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="uavugv eval closed-loop", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--trials", type=int, default=20, help="how many trials (at least 1)")
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument(
        "--world-seed",
        type=int,
        default=None,
        help="seed of the world, which draws the floor textures (default: --seed). A trial is replayed as it ran "
        "with --seed S --trials 1 --world-seed S0, S0 being the --seed of the run it came from",
    )
    p.add_argument("--transport", choices=["inproc", "zenoh"], default="inproc")
    p.add_argument(
        "--workers",
        type=int,
        default=1,
        help="inproc: trials in this many processes, each with its own world and models",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (else a short text summary)")
    p.add_argument("--out", default="runs/closedloop", help="folder for summary.csv/.md and worst_trial.png")
    p.add_argument("--fps", type=float, default=TrialConfig.fps)
    p.add_argument("--c1-size", type=int, default=TrialConfig.c1_size)
    p.add_argument("--c2-size", type=int, default=TrialConfig.c2_size)
    p.add_argument("--max-time-s", type=float, default=TrialConfig.max_time_s)
    p.add_argument("--renderer", choices=["auto", "egl", "tiny"], default="auto")
    p.add_argument(
        "--render",
        choices=["auto", "always"],
        default="auto",
        help="auto: render a camera only when a model reads it (truth inputs come from geometry)",
    )
    p.add_argument("--inputs", default="", help="force sources, e.g. detector=truth,collision=model")
    p.add_argument("--weights", default="", help="checkpoints instead of the shipped ones: heading=RUN/heading.json")
    p.add_argument(
        "--heading-noise-deg",
        type=float,
        default=0.0,
        help="Gaussian noise (σ) on truth headings, a stand-in for a heading model's error",
    )
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a controller setting")
    p.add_argument(
        "--heading-set", action="append", default=[], metavar="KEY=VALUE", help="a heading service setting (model)"
    )
    p.add_argument("--no-plot", action="store_true")
    args = p.parse_args(argv)
    if args.world_seed is None:
        args.world_seed = args.seed
    return args


def _pairs(pairs: list[str]) -> dict[str, Any]:
    changes: dict[str, Any] = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        changes[key.replace("-", "_")] = json.loads(value) if value[:1] in "-0123456789[{tf" else value
    return changes


def controller_settings(pairs: list[str]) -> ControllerSettings:
    from services.runtime.config import apply_changes

    return apply_changes(ControllerSettings(), _pairs(pairs))


# Flags a replay of one trial sets itself (or drops: it prints to the terminal and writes its own folder).
_REPLAY_DROP = {"--trials", "--seed", "--world-seed", "--workers", "--out"}


def replay_command(argv: list[str], seed: int, world_seed: int) -> str:
    """The command that runs trial `seed` of a batch alone, in the same world and with the same flags: a trial's
    world is drawn from --world-seed (the batch's --seed), so `--seed S --trials 1` alone would draw another."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
            continue
        flag = arg.split("=", 1)[0]
        if flag in _REPLAY_DROP or arg == "--json":
            skip = "=" not in arg and flag != "--json"
            continue
        kept.append(arg)
    tail = " ".join(shlex.quote(a) for a in kept)
    return f"uavugv eval closed-loop --trials 1 --seed {seed} --world-seed {world_seed}" + (f" {tail}" if tail else "")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    args.argv = list(argv)
    logging.basicConfig(level="WARNING", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if args.trials < 1:
        print(f"uavugv eval closed-loop: --trials {args.trials}: at least 1", file=sys.stderr)
        return 2
    try:
        settings = controller_settings(args.set)
    except ValueError as exc:
        print(f"uavugv eval closed-loop: {exc}", file=sys.stderr)
        return 2
    tc = TrialConfig(
        fps=args.fps,
        c1_size=args.c1_size,
        c2_size=args.c2_size,
        max_time_s=args.max_time_s,
        renderer=args.renderer,
        render=args.render,
    )
    want = dict(kv.split("=", 1) for kv in args.inputs.split(",") if kv)
    weights = dict(kv.split("=", 1) for kv in args.weights.split(",") if kv)
    stack_kw: dict[str, Any] = dict(
        want=want,
        heading_noise_deg=args.heading_noise_deg,
        weights=weights,
        heading_settings={"smoothing": "none", **_pairs(args.heading_set)},
    )
    stack = Stack(**stack_kw)
    t0 = time.monotonic()
    trials: list[Trial] = []
    if args.workers > 1 and args.transport == "inproc":
        seeds = [args.seed + i for i in range(args.trials)]
        for i, t in enumerate(run_parallel(stack, stack_kw, settings, tc, seeds, args.workers, args.world_seed)):
            trials.append(t)
            print(
                f"trial {i + 1}/{args.trials} seed {t.seed}: {t.outcome} success={t.success} "
                f"share<1°={t.share_ok:.2f} max={t.max_deg:.2f}° t={t.time_s:.1f}s",
                file=sys.stderr,
                flush=True,
            )
        return _finish(args, trials, stack, tc, settings, time.monotonic() - t0)
    world = make_world(tc, args.world_seed)
    link = None
    if args.transport == "zenoh":
        from services.evaluate.zenoh_loop import ZenohController

        # SIGTERM unwinds through `finally`, so the router and controller processes are stopped with us.
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
        link = ZenohController(settings, Path(args.out) / "logs", tc.fps)
    try:
        for i in range(args.trials):
            trials.append(run_trial(world, stack, settings, tc, args.seed + i, link))
            t = trials[-1]
            print(
                f"trial {i + 1}/{args.trials} seed {t.seed}: {t.outcome} success={t.success} "
                f"share<1°={t.share_ok:.2f} max={t.max_deg:.2f}° t={t.time_s:.1f}s",
                file=sys.stderr,
                flush=True,
            )
    finally:
        world.close()
        if link is not None:
            link.close()
    return _finish(args, trials, stack, tc, settings, time.monotonic() - t0)


def _finish(
    args: argparse.Namespace,
    trials: list[Trial],
    stack: Stack,
    tc: TrialConfig,
    settings: ControllerSettings,
    wall_s: float,
) -> int:
    summary = summarise(trials, stack, tc, wall_s, args.transport)
    summary["workers"] = args.workers if args.transport == "inproc" else 1
    summary["world_seed"] = args.world_seed
    summary["replay"] = {
        str(t.seed): replay_command(args.argv, t.seed, args.world_seed) for t in trials if not t.success
    }
    summary["controller"] = msgspec.to_builtins(settings)
    from services.evaluate.report import write_report

    summary["files"] = write_report(
        Path(args.out), trials, worst(trials) if trials else None, summary, plot=not args.no_plot
    )
    if args.json:
        print(json.dumps(summary))
    else:
        keys = (
            "trials",
            "success_rate",
            "landing_success_rate",
            "alignment_mae_deg",
            "alignment_max_deg",
            "collisions",
            "frame_to_command_ms_p50",
            "inputs",
        )
        print("\n".join(f"{k}: {summary[k]}" for k in keys))
        for seed, cmd in list(summary["replay"].items())[:5]:
            print(f"failed trial {seed}, alone: {cmd}")
    return 0
