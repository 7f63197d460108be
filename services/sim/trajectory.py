"""UGV trajectories: a unicycle driven by a speed / turn-rate profile, integrated by the world each physics step.

Kinematic on purpose: poses are set, not simulated, so a scene replays exactly from its seed on any machine and a
step costs microseconds.
"""

from __future__ import annotations

import math

import numpy as np

from services.sim.config import Trajectory, TrajectoryKind


def rates(tr: Trajectory, t: float) -> tuple[float, float]:
    """(forward speed m/s, turn rate rad/s) at time t since the scene started."""
    if tr.kind in ("straight", "cross_view"):
        return tr.speed, 0.0
    if tr.kind == "arc":
        return tr.speed, tr.turn
    if tr.kind == "s_curve":
        return tr.speed, tr.turn * math.sin(2.0 * math.pi * t / tr.period_s)
    if tr.kind == "stop_and_go":
        phase = (t % tr.period_s) / tr.period_s
        return (tr.speed if phase < tr.duty else 0.0), 0.0
    return 0.0, 0.0  # parked


class UnicycleState:
    def __init__(self, tr: Trajectory) -> None:
        self.tr = tr
        self.x, self.y, self.yaw = tr.x, tr.y, tr.yaw

    def advance(self, t: float, dt: float) -> None:
        v, w = rates(self.tr, t)
        # Midpoint integration: exact for straight lines, second-order for arcs.
        mid = self.yaw + 0.5 * w * dt
        self.x += v * math.cos(mid) * dt
        self.y += v * math.sin(mid) * dt
        self.yaw = math.atan2(math.sin(self.yaw + w * dt), math.cos(self.yaw + w * dt))


def sample(
    rng: np.random.Generator,
    kind: TrajectoryKind,
    origin: tuple[float, float, float],
    half_fov: float,
    dist: tuple[float, float],
    speed: tuple[float, float],
) -> Trajectory:
    """A trajectory that starts in the camera's view (or, for `cross_view`, beside it, heading across it).

    origin = (x, y, yaw) of the camera's ground footprint; half_fov is the horizontal half field of view (rad).
    Distances are uniform (not area-uniform), so near UGVs, whose boxes change fastest, are well represented.
    """
    ox, oy, oyaw = origin
    d = float(rng.uniform(*dist))
    v = float(rng.uniform(*speed))
    if kind == "cross_view":
        side = 1.0 if rng.random() < 0.5 else -1.0
        bearing = side * (half_fov + float(rng.uniform(0.05, 0.25)))
        heading = oyaw + bearing - side * math.pi / 2 + float(rng.uniform(-0.4, 0.4))  # across the view
    else:
        bearing = float(rng.uniform(-0.9, 0.9)) * half_fov
        heading = float(rng.uniform(-math.pi, math.pi))
    x = ox + d * math.cos(oyaw + bearing)
    y = oy + d * math.sin(oyaw + bearing)
    turn = 0.0
    if kind == "arc":
        turn = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.15, 0.6))
    elif kind == "s_curve":
        turn = float(rng.uniform(0.3, 0.9))
    return Trajectory(
        kind=kind,
        x=x,
        y=y,
        yaw=math.atan2(math.sin(heading), math.cos(heading)),
        speed=v,
        turn=turn,
        period_s=float(rng.uniform(2.5, 6.0)),
        duty=float(rng.uniform(0.4, 0.7)),
    )
