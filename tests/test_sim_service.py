"""The sim service: the lockstep clock waits for the command of the last frame (or a timeout); the realtime clock
paces frames; over real Zenoh, frames and commands close the loop one frame at a time."""

from __future__ import annotations

import subprocess
import threading
from typing import Any

import numpy as np
from conftest import uavugv, wait_until

from schemas.messages import BodyPose, Frame, Header, Intrinsics, MocapPose, VelocityCommand
from services.runtime import Node, NodeSettings
from services.sim.core import LockstepClock, RealtimeClock, SimCore


class FakeWorld:
    def __init__(self) -> None:
        self.time_s = 0.0
        self.commands: list[tuple[float, float, float, float]] = []
        self.steps: list[float] = []

    def apply_command(self, vx: float, vy: float, vz: float, yaw_rate: float) -> None:
        self.commands.append((vx, vy, vz, yaw_rate))

    def step(self, dt: float | None = None) -> None:
        self.steps.append(float(dt or 0.0))
        self.time_s += float(dt or 0.0)

    def render(self, camera: str = "c1", boxes: bool = True) -> tuple[np.ndarray, list[object]]:
        return np.zeros((4, 4), np.uint8), []

    def poses(self, noise: bool = True) -> list[BodyPose]:
        return [BodyPose(body="uav", position_m=(0.0, 0.0, 1.0), orientation_xyzw=(0.0, 0.0, 0.0, 1.0))]

    def collisions(self, margin_m: float = 0.0) -> list[object]:
        return []

    def intrinsics(self, camera: str = "c1") -> Intrinsics:
        return Intrinsics(fx=1.0, fy=1.0, cx=2.0, cy=2.0)


def cmd(frame_seq: int, vx: float = 0.5) -> VelocityCommand:
    return VelocityCommand(header=Header(stamp_ns=1, seq=frame_seq, source="controller"), frame_seq=frame_seq,
                           vx_mps=vx, vy_mps=0.0, vz_mps=0.0, yaw_rate_radps=0.0, state="approach")  # fmt: skip


def test_lockstep_waits_for_the_command_of_the_last_frame() -> None:
    world = FakeWorld()
    core = SimCore(world, LockstepClock(timeout_s=1.0), frame_dt=0.1, cmd_timeout_s=10.0)
    first = core.update(0.0, None)
    assert first is not None and first.seq == 0 and world.steps == []
    assert core.update(0.2, None) is None and core.update(0.9, None) is None  # waiting, no step taken
    tick = core.update(0.96, cmd(frame_seq=0, vx=1.0))  # the answer to frame 0 releases frame 1
    assert tick is not None and tick.seq == 1 and world.steps == [0.1]
    assert world.commands[-1] == (1.0, 0.0, 0.0, 0.0)
    assert core.update(1.0, cmd(frame_seq=0)) is None  # an old answer does not release frame 2
    assert core.update(1.9, None) is None
    late = core.update(1.97, None)  # ...the timeout does
    assert late is not None and late.seq == 2 and core.clock.timeouts == 1


def test_lockstep_speed_cap_holds_a_prompt_answer_until_the_frame_period() -> None:
    world = FakeWorld()
    core = SimCore(world, LockstepClock(timeout_s=1.0, min_period_s=0.1), frame_dt=0.1, cmd_timeout_s=10.0)
    assert core.update(0.0, None) is not None
    assert core.update(0.02, cmd(frame_seq=0)) is None  # answered at once, but the lab never runs ahead of time
    assert core.update(0.09, None) is None and world.steps == []
    tick = core.update(0.1, None)
    assert tick is not None and tick.seq == 1 and world.steps == [0.1]
    assert core.update(0.5, None) is None  # slower than the cap: it waits for the answer as before
    assert core.update(0.6, cmd(frame_seq=1)) is not None


def test_stale_command_leads_to_hover_and_realtime_paces() -> None:
    world = FakeWorld()
    core = SimCore(world, RealtimeClock(period_s=0.1), frame_dt=0.1, cmd_timeout_s=0.5)
    assert core.update(0.0, cmd(frame_seq=0, vx=1.0)) is not None
    assert core.update(0.05, None) is None
    assert core.update(0.1, None) is not None
    for now in (0.3, 0.5, 0.7):
        core.update(now, None)
    assert world.commands[-1] == (0.0, 0.0, 0.0, 0.0)  # no command for 0.5 s: hover
    assert abs(world.time_s - 0.7) < 1e-9  # realtime: the world follows the clock (in steps of at most 0.25 s)


def test_lockstep_over_zenoh(router: str) -> None:
    frames: list[Frame] = []
    mocap: list[MocapPose] = []
    with Node("controller", NodeSettings(connect=[router]), install_signals=False) as node:
        f_in = node.subscribe("frame_c1", newest_only=False)
        m_in = node.subscribe("mocap")
        pub = node.publisher("cmd_vel")

        def step(now: float) -> None:
            frames.extend(m for _, m in f_in.drain())
            mocap.extend(m for _, m in m_in.drain())

        t = threading.Thread(target=node.spin, args=(step,), kwargs={"period_s": 0.02, "duration_s": 120})
        t.start()
        proc = uavugv("run", "sim", "--connect", router, "--clock", "lockstep", "--lockstep-timeout-s", "60",
                      "--width", "48", "--height", "48", "--no-c2", "--max-frames", "3", "--fps", "10",
                      stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
        try:
            for k in range(3):
                wait_until(lambda k=k: len(frames) > k, 90, f"frame {k}")
                got: Any = frames[k]
                assert got.header.seq == k and (got.width, got.height, len(got.data)) == (48, 48, 48 * 48)
                assert len(frames) == k + 1  # nothing more until the command for frame k arrives (60 s timeout)
                pub.put(cmd(frame_seq=k))
            out, _ = proc.communicate(timeout=60)
            assert proc.returncode == 0, out.decode()
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            node.stop.set()
            node.wake.set()
            t.join(10)
    assert [f.header.seq for f in frames] == [0, 1, 2]
    assert frames[0].intrinsics is not None and frames[0].intrinsics.cx == 24.0
    assert mocap and any(b.body == "uav" for b in mocap[0].bodies)


def test_live_lab_scenes_keep_ugv_paths_clear_unless_asked_not_to() -> None:
    from services.sim.main import world_config
    from services.sim.settings import SimSettings

    cfg = world_config(SimSettings())
    assert cfg.obstacle_path_clear_s == cfg.ugv_path_clear_s == 60.0
    old = world_config(SimSettings(path_clear_s=0.0))
    assert old.obstacle_path_clear_s == old.ugv_path_clear_s == 0.0
