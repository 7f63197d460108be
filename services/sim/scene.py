"""Sampling a concrete Scene from a WorldConfig's ranges, with one numpy Generator (so a seed fixes the scene)."""

from __future__ import annotations

import math

import msgspec
import numpy as np

from services.sim.bodies import HUSKY_HALF_M
from services.sim.config import Lighting, Obstacle, Scene, Trajectory, WorldConfig
from services.sim.footprints import clear_path, path_poses
from services.sim.geometry import focal_px, ground_distance_range
from services.sim.trajectory import sample as sample_trajectory

N_FLOORS = 12
MIN_GAP_M = 1.4  # between UGV starts, and between a UGV start and an obstacle
PATH_MARGIN_M = 0.15  # between a UGV's footprint circle and an obstacle's, anywhere along the UGV's path
UGV_CLEAR_MARGIN_M = 0.05  # around each Husky's footprint rectangle, when UGVs keep clear of each other
UGV_CLEAR_TRIES = 200  # draws for a UGV whose path must keep clear of the others' (else it is left out)


def view_origin(cfg: WorldConfig, uav: tuple[float, float, float, float]) -> tuple[float, float, float]:
    x, y, _, yaw = uav
    mx = cfg.c1.mount_xyz[0]
    return x + mx * math.cos(yaw), y + mx * math.sin(yaw), yaw


def view_distances(cfg: WorldConfig, height_m: float, pitch_deg: float) -> tuple[float, float]:
    near, far = ground_distance_range(height_m, pitch_deg, cfg.c1.fov_deg, cfg.ugv_distance_m[1])
    lo = max(cfg.ugv_distance_m[0], near + 0.3)
    hi = max(lo + 0.5, min(cfg.ugv_distance_m[1], far))
    return lo, hi


def half_hfov(cfg: WorldConfig) -> float:
    return math.atan((cfg.c1.width / 2.0) / focal_px(cfg.c1))


def sample_uav(cfg: WorldConfig, rng: np.random.Generator) -> tuple[tuple[float, float, float, float], float]:
    if cfg.uav_pose == "fixed":
        x, y, z, yaw_deg = cfg.uav_start
        return (x, y, z, math.radians(yaw_deg)), cfg.c1.pitch_deg
    uav = (
        float(rng.uniform(-3, 3)),
        float(rng.uniform(-3, 3)),
        float(rng.uniform(*cfg.uav_height_m)),
        float(rng.uniform(-math.pi, math.pi)),
    )
    return uav, float(rng.uniform(*cfg.c1_pitch_deg))


def _far_enough(x: float, y: float, others: list[tuple[float, float]], gap: float) -> bool:
    return all(math.hypot(x - ox, y - oy) >= gap for ox, oy in others)


def sample_ugvs(
    cfg: WorldConfig, rng: np.random.Generator, uav: tuple[float, float, float, float], pitch_deg: float, count: int
) -> tuple[Trajectory, ...]:
    origin = view_origin(cfg, uav)
    dist = view_distances(cfg, uav[2], pitch_deg)
    out: list[Trajectory] = []
    clear_s = cfg.ugv_path_clear_s
    poses: list[np.ndarray] = []  # the accepted UGVs' paths, when they must keep clear of each other

    # Clear paths are rarer than far-apart starts at close range: more tries keep the UGV count near the
    # original's (a clear scene's draws are the same either way: its first far-enough try is clear).
    tries = 30 if clear_s <= 0 else UGV_CLEAR_TRIES

    def clear(tr: Trajectory) -> np.ndarray | None:  # its path's poses when it keeps clear of the others'
        return clear_path(tr, poses, clear_s, UGV_CLEAR_MARGIN_M)

    for _ in range(count):
        if out and cfg.ugv_pair_share > 0 and rng.random() < cfg.ugv_pair_share:
            partner = out[int(rng.integers(len(out)))]
            if clear_s <= 0:
                out.append(_pair_of(partner, origin, rng))
                continue
            for _try in range(tries):
                pair = _pair_of(partner, origin, rng)
                if (mine := clear(pair)) is not None:
                    break
            if mine is not None:
                out.append(pair)
                poses.append(mine)
                continue
        placed: tuple[Trajectory, np.ndarray] | None = None  # with its path's poses
        for _try in range(tries):
            kind = cfg.trajectories[int(rng.integers(len(cfg.trajectories)))]
            tr = sample_trajectory(rng, kind, origin, half_hfov(cfg), dist, cfg.ugv_speed_mps)
            if not _far_enough(tr.x, tr.y, [(t.x, t.y) for t in out], MIN_GAP_M):
                continue
            if clear_s <= 0:
                break
            if (mine := clear(tr)) is not None:
                placed = tr, mine
                break
        if clear_s <= 0:
            out.append(tr)  # the original draw: the last try, far enough or not
        elif placed is not None:  # with clear paths asked for, a UGV that finds none in its tries is left out
            out.append(placed[0])
            poses.append(placed[1])
    return tuple(out)


def _pair_of(partner: Trajectory, origin: tuple[float, float, float], rng: np.random.Generator) -> Trajectory:
    """`partner`'s path moved 1.1-1.8 m nearer or farther along the line of sight (within ~30 deg of it): the
    two keep that offset while they drive, so they overlap in the image for the whole episode. 1.1 m clears a
    Husky's length (0.99 m) in line; kinematic bodies would otherwise pass through each other."""
    bearing = math.atan2(partner.y - origin[1], partner.x - origin[0])
    angle = bearing + float(rng.uniform(-0.5, 0.5)) + (math.pi if rng.random() < 0.5 else 0.0)
    gap = float(rng.uniform(1.1, 1.8))
    return msgspec.structs.replace(partner, x=partner.x + gap * math.cos(angle), y=partner.y + gap * math.sin(angle))


def path_points(tr: Trajectory, duration_s: float, dt: float = 0.1) -> np.ndarray:
    """(N, 2) ground positions of a trajectory over `duration_s`, the world's integration at a coarser step."""
    return path_poses(tr, duration_s, dt)[:, :2]


def _obstacle_at(rng: np.random.Generator, x: float, y: float) -> Obstacle:
    grey = float(rng.uniform(0.15, 0.9))
    if rng.random() < 0.5:
        size = (float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.3, 1.4)))
        return Obstacle(kind="box", x=x, y=y, yaw=float(rng.uniform(-math.pi, math.pi)), size=size, grey=grey)
    r = float(rng.uniform(0.08, 0.3))
    return Obstacle(kind="pillar", x=x, y=y, size=(r, r, float(rng.uniform(1.0, 2.5))), grey=grey)


def _clear_of(ob: Obstacle, paths: list[np.ndarray]) -> bool:
    radius = math.hypot(ob.size[0], ob.size[1]) / 2.0 if ob.kind == "box" else ob.size[0]
    gap = radius + math.hypot(*HUSKY_HALF_M) + PATH_MARGIN_M
    return all(float(np.min(np.hypot(p[:, 0] - ob.x, p[:, 1] - ob.y))) >= gap for p in paths)


def _screen(
    rng: np.random.Generator,
    origin: tuple[float, float],
    lo: float,
    ugvs: list[tuple[float, float]],
    placed: list[Obstacle],
    paths: list[np.ndarray] | None,
) -> Obstacle | None:
    """An obstacle on the camera's line of sight to one UGV's start, 1.2-2.2 m nearer than it and up to 0.5 m to
    either side, so it hides part of that UGV for some of the episode: the partly hidden views the heading model
    reads worst, which free placement makes rarely. None when 30 tries find no place."""
    ox, oy = origin
    for _try in range(30):
        ux, uy = ugvs[int(rng.integers(len(ugvs)))]
        bearing, dist = math.atan2(uy - oy, ux - ox), math.hypot(ux - ox, uy - oy)
        d, side = dist - float(rng.uniform(1.2, 2.2)), float(rng.uniform(-0.5, 0.5))
        x = ox + d * math.cos(bearing) - side * math.sin(bearing)
        y = oy + d * math.sin(bearing) + side * math.cos(bearing)
        if d < lo or not _far_enough(x, y, ugvs, 1.2) or not _far_enough(x, y, [(o.x, o.y) for o in placed], MIN_GAP_M):
            continue
        ob = _obstacle_at(rng, x, y)
        if paths is None or _clear_of(ob, paths):
            return ob
    return None


def sample_obstacles(
    cfg: WorldConfig,
    rng: np.random.Generator,
    uav: tuple[float, float, float, float],
    pitch_deg: float,
    count: int,
    keep_clear: list[tuple[float, float]],
    paths: list[np.ndarray] | None = None,
) -> tuple[Obstacle, ...]:
    """`paths` (see `path_points`): obstacles also keep clear of the UGVs' whole paths; one that finds no such
    place in 30 tries is left out. Without them the draws are exactly the original ones (old seeds replay)."""
    ox, oy, oyaw = view_origin(cfg, uav)
    lo, hi = view_distances(cfg, uav[2], pitch_deg)
    out: list[Obstacle] = []
    for _ in range(count):
        if cfg.obstacle_screen_share > 0 and keep_clear and rng.random() < cfg.obstacle_screen_share:
            screen = _screen(rng, (ox, oy), lo, keep_clear, out, paths)
            if screen is not None:
                out.append(screen)
                continue
        placed: Obstacle | None = None
        for _try in range(30):
            d = float(rng.uniform(lo + 0.5, hi + 1.0))
            b = float(rng.uniform(-1.1, 1.1)) * half_hfov(cfg)
            x, y = ox + d * math.cos(oyaw + b), oy + d * math.sin(oyaw + b)
            if not _far_enough(x, y, keep_clear + [(o.x, o.y) for o in out], MIN_GAP_M):
                continue
            if paths is None:
                break
            ob = _obstacle_at(rng, x, y)
            if _clear_of(ob, paths):
                placed = ob
                break
        if paths is None:
            out.append(_obstacle_at(rng, x, y))
        elif placed is not None:
            out.append(placed)
    return tuple(out)


def sample_lighting(cfg: WorldConfig, rng: np.random.Generator) -> Lighting:
    g = cfg.light_gradient
    az, el = float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(0.6, 1.4))
    return Lighting(
        gain=float(rng.uniform(*cfg.light_gain)),
        gradient=(float(rng.uniform(-g, g)), float(rng.uniform(-g, g))),
        gamma=float(rng.uniform(0.85, 1.15)),
        noise_sigma=float(rng.uniform(*cfg.noise_sigma)),
        light_dir=(math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)),
    )


def sample_scene(cfg: WorldConfig, rng: np.random.Generator, seed: int) -> Scene:
    uav, pitch = sample_uav(cfg, rng)
    n_ugv = int(rng.integers(cfg.ugv_count[0], cfg.ugv_count[1] + 1))
    ugvs = sample_ugvs(cfg, rng, uav, pitch, min(n_ugv, cfg.max_ugvs))
    n_obs = int(rng.integers(cfg.obstacle_count[0], cfg.obstacle_count[1] + 1))
    paths = [path_points(t, cfg.obstacle_path_clear_s) for t in ugvs] if cfg.obstacle_path_clear_s > 0 else None
    starts = [(t.x, t.y) for t in ugvs]
    obstacles = sample_obstacles(cfg, rng, uav, pitch, min(n_obs, cfg.max_obstacles), starts, paths)
    return Scene(
        seed=seed,
        uav=uav,
        c1_pitch_deg=pitch,
        ugvs=ugvs,
        obstacles=obstacles,
        floor=int(rng.integers(N_FLOORS)) if cfg.floor_textures else -1,
        floor_grey=float(rng.uniform(0.75, 1.0)),
        lighting=sample_lighting(cfg, rng),
    )
