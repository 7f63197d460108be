"""Sim service settings: the clock, frame rates and sizes, and the scene the lab starts with."""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from services.runtime import NodeSettings


class SimSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    # realtime: frames at `fps` of wall-clock time; lockstep: the world advances one frame (1 / fps of sim time)
    # only when the command for the last frame arrives (VelocityCommand.frame_seq), or after `lockstep_timeout_s`.
    clock: Literal["realtime", "lockstep"] = "realtime"
    fps: Annotated[float, Meta(gt=0.0, le=240.0)] = 15.0
    lockstep_timeout_s: Annotated[float, Meta(gt=0.0, le=600.0)] = 1.0
    # lockstep: at most this many times real time (1: the lab never runs ahead of the wall clock, so a fast
    # machine sees a realtime flight and a slow one a slowed-down one); 0: as fast as the commands come.
    lockstep_max_speed: Annotated[float, Meta(ge=0.0, le=1000.0)] = 0.0
    mocap_rate_hz: Annotated[float, Meta(gt=0.0, le=1000.0)] = 100.0  # realtime clock only
    cmd_timeout_s: Annotated[float, Meta(gt=0.0, le=60.0)] = 0.5  # no command for this long: velocity to zero
    width: Annotated[int, Meta(ge=16, le=4096)] = 640
    height: Annotated[int, Meta(ge=16, le=4096)] = 640
    fov_deg: Annotated[float, Meta(gt=1.0, lt=170.0)] = 60.0
    pitch_deg: Annotated[float, Meta(ge=-90.0, le=90.0)] = 20.0
    c2: bool = True
    c2_size: Annotated[int, Meta(ge=16, le=4096)] = 320
    renderer: Literal["auto", "egl", "tiny"] = "auto"
    seed: Annotated[int, Meta(ge=0)] = 0
    ugvs: Annotated[str, Meta(pattern=r"^\d+(-\d+)?$")] = "1-3"
    obstacles: Annotated[str, Meta(pattern=r"^\d+(-\d+)?$")] = "0-3"
    uav_x: Annotated[float, Meta(ge=-1e3, le=1e3)] = 0.0
    uav_y: Annotated[float, Meta(ge=-1e3, le=1e3)] = 0.0
    uav_z: Annotated[float, Meta(ge=0.0, le=100.0)] = 1.5
    uav_yaw_deg: Annotated[float, Meta(ge=-180.0, le=180.0)] = 0.0
    ugv_speed: Annotated[str, Meta(pattern=r"^\d+(\.\d+)?(-\d+(\.\d+)?)?$")] = "0.2-1.0"  # m/s range
    respawn_s: Annotated[float, Meta(ge=0.0)] = 0.0  # >0: a new scene (next seed) every this many sim seconds
    # No UGV drives through an obstacle or another UGV within this many sim seconds of a scene's start (0: scenes
    # drawn as before this option; the closed-loop trials clear their 45 s the same way).
    path_clear_s: Annotated[float, Meta(ge=0.0, le=600.0)] = 60.0
    mocap_noise_m: Annotated[float, Meta(ge=0.0, le=1.0)] = 0.0
    max_frames: Annotated[int, Meta(ge=0)] = 0  # 0: no limit
    duration_s: Annotated[float, Meta(ge=0.0)] = 0.0  # 0: until stopped
