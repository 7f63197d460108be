"""UGV footprints on the ground: whether two Huskies' rectangles overlap, along their whole paths.

UGVs in the lab are kinematic bodies (they follow their trajectories exactly and never collide), so nothing in
the physics stops two of them from driving through each other. A real lab cannot show that, and the views it
gives (one UGV's body inside another's, boxes drawn round the pair of them) are not views a detector or the
heading model will ever meet, so scene sampling can ask for paths that keep clear of each other.
"""

from __future__ import annotations

import numpy as np

from services.sim.bodies import HUSKY_HALF_M
from services.sim.config import Trajectory
from services.sim.trajectory import UnicycleState


def path_poses(tr: Trajectory, duration_s: float, dt: float = 0.1) -> np.ndarray:
    """(N, 3) ground poses (x, y, yaw) of a trajectory over `duration_s`, the world's integration at a coarser step."""
    state, poses, t = UnicycleState(tr), [(tr.x, tr.y, tr.yaw)], 0.0
    while t < duration_s:
        state.advance(t, dt)
        t += dt
        poses.append((state.x, state.y, state.yaw))
    return np.asarray(poses)


def overlap(a: np.ndarray, b: np.ndarray, half: tuple[float, float] = HUSKY_HALF_M, margin: float = 0.0) -> np.ndarray:
    """Per row of two (N, 3) pose arrays: do the two rectangles (half extents `half`, each grown by `margin`)
    overlap? The separating-axis test: two rectangles are apart if and only if their projections part on one of
    the four edge directions."""
    hx, hy = half[0] + margin, half[1] + margin
    d = b[:, :2] - a[:, :2]
    axes = []
    for yaw in (a[:, 2], b[:, 2]):
        c, s = np.cos(yaw), np.sin(yaw)
        axes += [np.stack([c, s], 1), np.stack([-s, c], 1)]
    ea, eb = axes[:2], axes[2:]
    apart = np.zeros(len(a), bool)
    for u in axes:
        reach = sum(h * np.abs(np.sum(e * u, 1)) for h, e in ((hx, ea[0]), (hy, ea[1]), (hx, eb[0]), (hy, eb[1])))
        apart |= np.abs(np.sum(d * u, 1)) > reach
    return ~apart


def clear_path(tr: Trajectory, others: list[np.ndarray], duration_s: float, margin: float) -> np.ndarray | None:
    """`tr`'s poses over `duration_s` (`path_poses`) when its footprint keeps clear of every pose array in `others`
    (the same duration) all along, else None; the caller keeps the poses of the paths it accepts."""
    mine = path_poses(tr, duration_s)
    return None if any(bool(overlap(mine, p, margin=margin).any()) for p in others) else mine
