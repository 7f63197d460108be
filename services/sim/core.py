"""Transport-free logic of the sim service: the two clocks and the frame/command/step cycle.

Lockstep makes closed-loop runs reproducible on any machine: frame k is published, the world waits for the
VelocityCommand carrying frame_seq = k, applies it and advances one frame period, then renders frame k + 1. A
controller that never answers does not freeze the lab: after `timeout_s` the world advances anyway (counted).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from schemas.messages import BodyPose, Intrinsics, VelocityCommand


class SimWorld(Protocol):
    time_s: float

    def apply_command(self, vx: float, vy: float, vz: float, yaw_rate: float) -> None: ...
    def step(self, dt: float | None = None) -> None: ...
    def render(self, camera: str = "c1", boxes: bool = True) -> tuple[NDArray[np.uint8], list[object]]: ...
    def poses(self, noise: bool = True) -> list[BodyPose]: ...
    def collisions(self, margin_m: float = 0.0) -> list[object]: ...
    def intrinsics(self, camera: str = "c1") -> Intrinsics: ...


@dataclass
class LockstepClock:
    timeout_s: float
    # A speed cap: frames no faster than one per min_period_s of wall time on average (a frame noticed late lets
    # the next one come that much sooner, as the realtime clock does, so a fast stack runs at real time).
    min_period_s: float = 0.0
    awaited_seq: int = -1  # the frame whose command we wait for
    published_at: float | None = None
    due_s: float | None = None
    timeouts: int = 0

    def ready(self, now: float, answered_seq: int) -> bool:
        if self.published_at is None:
            return True
        if self.due_s is not None and now < self.due_s:
            return False
        if answered_seq >= self.awaited_seq:
            return True
        if now - self.published_at >= self.timeout_s:
            self.timeouts += 1
            return True
        return False

    def published(self, seq: int, now: float) -> None:
        self.awaited_seq, self.published_at = seq, now
        if self.min_period_s:
            self.due_s = now + self.min_period_s if self.due_s is None else max(self.due_s + self.min_period_s, now)


@dataclass
class RealtimeClock:
    period_s: float
    next_s: float | None = None
    timeouts: int = 0

    def ready(self, now: float, answered_seq: int) -> bool:
        return self.next_s is None or now >= self.next_s

    def published(self, seq: int, now: float) -> None:
        self.next_s = now + self.period_s if self.next_s is None else max(self.next_s + self.period_s, now)


@dataclass
class Tick:
    seq: int
    sim_time_s: float
    c1: NDArray[np.uint8]  # C2 is drawn by the service after C1 is published (main.py), not here
    poses: list[BodyPose]
    collisions: list[str] = field(default_factory=list)


class SimCore:
    """`update(now, command)` is handed the newest command (or None) and returns a Tick when a frame is due."""

    def __init__(self, world: SimWorld, clock: LockstepClock | RealtimeClock, frame_dt: float,
                 cmd_timeout_s: float) -> None:  # fmt: skip
        self.world = world
        self.clock = clock
        self.frame_dt = frame_dt
        self.cmd_timeout_s = cmd_timeout_s
        self.seq = 0
        self.answered_seq = -1
        self.last_cmd_s: float | None = None
        self.last_step_s: float | None = None
        self.lockstep = isinstance(clock, LockstepClock)

    def command(self, cmd: VelocityCommand, now: float) -> None:
        self.world.apply_command(cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps)
        self.answered_seq = max(self.answered_seq, cmd.frame_seq)
        self.last_cmd_s = now

    def advance_realtime(self, now: float) -> None:
        """Realtime clock: the world follows the wall clock (called at the mocap rate)."""
        if self.last_step_s is not None:
            self.world.step(min(now - self.last_step_s, 0.25))
        self.last_step_s = now

    def update(self, now: float, cmd: VelocityCommand | None) -> Tick | None:
        if cmd is not None:
            self.command(cmd, now)
        if self.last_cmd_s is not None and now - self.last_cmd_s > self.cmd_timeout_s:
            self.world.apply_command(0.0, 0.0, 0.0, 0.0)  # failsafe: a silent controller gets a hovering UAV
            self.last_cmd_s = None
        if not self.lockstep:
            self.advance_realtime(now)
        if not self.clock.ready(now, self.answered_seq):
            return None
        if self.lockstep and self.seq > 0:
            self.world.step(self.frame_dt)
        c1, _ = self.world.render("c1", boxes=False)
        hits = [str(getattr(c, "body", c)) for c in self.world.collisions()]
        tick = Tick(self.seq, self.world.time_s, c1, self.world.poses(), hits)
        self.clock.published(self.seq, now)
        self.seq += 1
        return tick
