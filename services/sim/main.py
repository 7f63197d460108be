"""Sim service: the simulated lab as a frame source — publishes C1/C2 Frames and MocapPose, takes cmd_vel."""

from __future__ import annotations

import logging
import time
from collections import deque

import msgspec
import numpy as np

from schemas.messages import Frame, Header, MocapPose
from services.runtime import Node, load_settings
from services.sim.config import CameraConfig, WorldConfig
from services.sim.core import LockstepClock, RealtimeClock, SimCore, Tick
from services.sim.settings import SimSettings

log = logging.getLogger("sim")


def _range(text: str) -> tuple[int, int]:
    lo, _, hi = text.partition("-")
    return int(lo), int(hi or lo)


def _frange(text: str) -> tuple[float, float]:
    lo, _, hi = text.partition("-")
    return float(lo), float(hi or lo)


def world_config(s: SimSettings) -> WorldConfig:
    base = WorldConfig()
    c1 = msgspec.structs.replace(base.c1, width=s.width, height=s.height, fov_deg=s.fov_deg, pitch_deg=s.pitch_deg)
    c2 = msgspec.structs.replace(base.c2, width=s.c2_size, height=s.c2_size)
    ugvs = _range(s.ugvs)
    return msgspec.structs.replace(
        base, seed=s.seed, renderer=s.renderer, c1=c1, c2=c2 if s.c2 else CameraConfig(width=16, height=16),
        ugv_count=ugvs, max_ugvs=max(base.max_ugvs, ugvs[1]), obstacle_count=_range(s.obstacles),
        uav_start=(s.uav_x, s.uav_y, s.uav_z, s.uav_yaw_deg), c1_pitch_deg=(s.pitch_deg, s.pitch_deg),
        mocap_noise_m=s.mocap_noise_m, ugv_speed_mps=_frange(s.ugv_speed),
        obstacle_path_clear_s=s.path_clear_s, ugv_path_clear_s=s.path_clear_s,
    )  # fmt: skip


class _Loop:
    def __init__(self, node: Node, core: SimCore, s: SimSettings) -> None:
        self.node, self.core, self.s = node, core, s
        self.cmd = node.subscribe("cmd_vel")  # not tracked for freshness: the lab runs fine with no controller
        self.pub = {"c1": node.publisher("frame_c1"), "c2": node.publisher("frame_c2")}
        self.mocap = node.publisher("mocap")
        self.mocap_period = 1.0 / s.mocap_rate_hz
        self.next_mocap = 0.0
        self.frames = 0
        self.scenes = 0
        self.recent: deque[tuple[float, float]] = deque()  # (wall, sim time) of the last 5 s of frames

    def _frame(self, camera: str, img: np.ndarray, tick: Tick, stamp: int) -> None:
        h, w = img.shape
        header = Header(stamp_ns=stamp, seq=tick.seq, source="sim")
        self.pub[camera].put(Frame(header=header, camera=camera, width=w, height=h, encoding="mono8",  # type: ignore[arg-type]
                                   data=img.tobytes(), intrinsics=self.core.world.intrinsics(camera)))  # fmt: skip

    def _mocap(self, seq: int) -> None:
        self.mocap.put(MocapPose(header=Header(stamp_ns=time.time_ns(), seq=seq, source="sim"),
                                 bodies=self.core.world.poses()))  # fmt: skip

    def step(self, now: float) -> None:
        latest = None
        for _, msg in self.cmd.drain():
            latest = msg
        if self.s.respawn_s and self.core.world.time_s >= self.s.respawn_s * (self.scenes + 1):
            self.scenes += 1  # UGVs drive out of view in time: a fresh scene keeps a long demo interesting
            world = self.core.world
            elapsed = world.time_s
            world.reset(seed=self.s.seed + self.scenes)  # type: ignore[attr-defined]
            world.time_s = elapsed
        tick = self.core.update(now, latest)
        if tick is not None:
            stamp = time.time_ns()
            self._frame("c1", tick.c1, tick, stamp)
            if self.s.c2:  # drawn after C1 is out, so the detector's work overlaps the C2 render (lockstep: -77 ms)
                self._frame("c2", self.core.world.render("c2", boxes=False)[0], tick, stamp)
            if self.s.clock == "lockstep":
                self._mocap(tick.seq)  # one sample per world step
            self.frames += 1
            m = self.node.metrics
            self.recent.append((now, tick.sim_time_s))
            while len(self.recent) > 2 and now - self.recent[0][0] > 5.0:
                self.recent.popleft()
            (t0, sim0), (t1, sim1) = self.recent[0], self.recent[-1]
            wall = max(t1 - t0, 1e-9)  # over the last few seconds, so a slow start does not linger in the figure
            m.update(frames=self.frames, sim_time_s=tick.sim_time_s, timeouts=self.core.clock.timeouts,
                     fps=(len(self.recent) - 1) / wall, speed=(sim1 - sim0) / wall,  # sim seconds per wall second
                     collisions=len(tick.collisions))  # fmt: skip
            self.node.detail = f"collision: {','.join(tick.collisions)}" if tick.collisions else ""
            if self.s.max_frames and self.frames >= self.s.max_frames:
                log.info("published %d frames (--max-frames)", self.frames)
                self.node.stop.set()
        if self.s.clock == "realtime" and now >= self.next_mocap:
            self._mocap(self.mocap.seq)
            self.next_mocap = max(self.next_mocap + self.mocap_period, now)


def main(argv: list[str] | None = None) -> int:
    s = load_settings(SimSettings, "sim", argv, description=__doc__)
    from services.sim.world import World  # pybullet only when the service really starts

    with World(world_config(s)) as world, Node("sim", s) as node:
        pace = 1.0 / (s.fps * s.lockstep_max_speed) if s.lockstep_max_speed else 0.0
        clock = LockstepClock(s.lockstep_timeout_s, pace) if s.clock == "lockstep" else RealtimeClock(1.0 / s.fps)
        core = SimCore(world, clock, 1.0 / s.fps, s.cmd_timeout_s)  # type: ignore[arg-type]
        loop = _Loop(node, core, s)
        # Lockstep wakes on each command; the period only bounds how late the speed cap or the timeout is noticed.
        lockstep_period = min(0.02, s.lockstep_timeout_s, pace / 8 if pace else 0.02)
        period = min(1.0 / s.fps, 1.0 / s.mocap_rate_hz) if s.clock == "realtime" else lockstep_period
        log.info("sim up: %s clock, %.1f fps, renderer %s", s.clock, s.fps, world.renderer)
        node.spin(loop.step, period_s=period, duration_s=s.duration_s or None)
    return 0
