"""Typed configuration of the simulated lab, and of one scene in it.

`WorldConfig` says what kind of scenes a world samples (ranges); `Scene` is one concrete sample (exact poses,
trajectories, obstacles, lighting). `World.sample_scene(rng)` turns the first into the second, and a task that needs
a special layout (an obstacle dead ahead, a decoy pad) edits the Scene before `World.reset(scene=...)`.
Angles are degrees in configs (what people type), radians inside the world.
"""

from __future__ import annotations

from typing import Literal

import msgspec

Renderer = Literal["auto", "egl", "tiny"]
TrajectoryKind = Literal["straight", "arc", "s_curve", "stop_and_go", "cross_view", "parked"]
TRAJECTORY_KINDS: tuple[TrajectoryKind, ...] = ("straight", "arc", "s_curve", "stop_and_go", "cross_view")


class CameraConfig(msgspec.Struct, frozen=True, kw_only=True):
    """A pinhole camera on the UAV. `fov_deg` is the vertical field of view; pixels are square."""

    width: int = 640
    height: int = 640
    fov_deg: float = 60.0
    pitch_deg: float = 20.0  # positive looks down; 90 = straight down
    mount_xyz: tuple[float, float, float] = (0.30, 0.0, 0.0)  # body frame (REP-103), metres from the UAV centre
    near_m: float = 0.03
    far_m: float = 60.0


def default_c2() -> CameraConfig:
    return CameraConfig(width=320, height=320, fov_deg=70.0, pitch_deg=90.0, mount_xyz=(0.0, 0.0, -0.12))


class WorldConfig(msgspec.Struct, frozen=True, kw_only=True):
    seed: int = 0
    renderer: Renderer = "auto"
    c1: CameraConfig = msgspec.field(default_factory=CameraConfig)
    c2: CameraConfig = msgspec.field(default_factory=default_c2)
    # Scene ranges (inclusive). Defaults are the paper's lab: 1-3 UGVs, 0-3 obstacles, moderate light.
    ugv_count: tuple[int, int] = (1, 3)
    obstacle_count: tuple[int, int] = (0, 3)
    ugv_distance_m: tuple[float, float] = (1.5, 10.0)  # from the UAV, along the ground
    # Share of UGVs after the first that drive in formation with an earlier one, 1.1-1.8 m nearer or farther
    # along the line of sight: two UGVs that overlap in C1 for a whole episode, the scenes where the detector
    # draws one box round both (scene.sample_ugvs). 0 draws exactly the original scenes (old seeds replay).
    ugv_pair_share: float = 0.0
    # Share of obstacles placed in front of a UGV on C1's line of sight (scene._screen) instead of anywhere in
    # view: partly hidden UGVs, rare otherwise. 0 draws exactly the original scenes (old seeds replay).
    obstacle_screen_share: float = 0.0
    # Seconds of every UGV's path that obstacles keep clear of (0: only their start points). UGVs are kinematic
    # and would drive straight through an obstacle in their way, carrying a landing UAV into it; real ones stop
    # or steer round. The closed-loop eval sets its trial length here.
    obstacle_path_clear_s: float = 0.0
    # Seconds from the start for which the UGVs' footprints keep clear of each other (scene.sample_ugvs; 0: only
    # their start points keep 1.4 m apart). Kinematic UGVs drive through each other otherwise, one Husky's body
    # inside another's, a view no real lab gives. The detection task's episodes last 4 s. 0 draws exactly the
    # original scenes (old seeds replay).
    ugv_path_clear_s: float = 0.0
    ugv_speed_mps: tuple[float, float] = (0.2, 1.0)
    trajectories: tuple[TrajectoryKind, ...] = TRAJECTORY_KINDS
    light_gain: tuple[float, float] = (0.75, 1.25)  # image brightness multiplier
    light_gradient: float = 0.25  # max brightness change across the image (uneven lighting)
    noise_sigma: tuple[float, float] = (0.0, 2.0)  # sensor noise, grey levels
    floor_textures: bool = True
    pads: bool = True  # a landing pad on each UGV's top plate
    # The UAV: fixed (the paper: one stationary pose per dataset) or varied per scene.
    uav_pose: Literal["fixed", "varied"] = "fixed"
    uav_start: tuple[float, float, float, float] = (0.0, 0.0, 1.5, 0.0)  # x, y, z (m), yaw (deg)
    uav_height_m: tuple[float, float] = (1.0, 3.0)  # varied only
    c1_pitch_deg: tuple[float, float] = (20.0, 20.0)  # per-scene C1 pitch range (varied poses use it)
    # Kinematics and physics.
    physics_dt: float = 0.01
    uav_tau_s: float = 0.25  # first-order lag from command to velocity
    uav_max_speed_mps: float = 2.0  # horizontal
    uav_max_vz_mps: float = 1.0
    uav_max_yaw_rate_radps: float = 1.5
    uav_size_m: tuple[float, float, float] = (0.50, 0.50, 0.15)  # collision box
    # Mocap (VICON-like) noise on reported poses.
    mocap_noise_m: float = 0.0
    mocap_noise_deg: float = 0.0
    # Labels: a UGV with less than this share of its unoccluded pixels visible is flagged occluded.
    occlusion_threshold: float = 0.5
    occlusion: Literal["hull", "render"] = "hull"  # how the unoccluded pixel count is found (labels.py)
    # Amodal UGV boxes: the extent a partly hidden UGV would cover with nothing in front (one more render per
    # hidden UGV), kept beside the visible box; the detection task labels with it when set.
    amodal_boxes: bool = False
    max_ugvs: int = 6  # bodies pre-loaded (the pool); ugv_count may not exceed it
    max_obstacles: int = 8


class Trajectory(msgspec.Struct, frozen=True, kw_only=True):
    """A unicycle path: start pose plus a speed/turn-rate profile of `kind` (see services/sim/trajectory.py)."""

    kind: TrajectoryKind
    x: float
    y: float
    yaw: float  # rad
    speed: float  # m/s
    turn: float = 0.0  # rad/s (arc), or amplitude (s_curve)
    period_s: float = 4.0  # s_curve period, or stop_and_go cycle
    duty: float = 0.6  # stop_and_go: share of each cycle spent driving


class Obstacle(msgspec.Struct, frozen=True, kw_only=True):
    kind: Literal["box", "pillar"]
    x: float
    y: float
    yaw: float = 0.0
    size: tuple[float, float, float] = (0.5, 0.5, 1.0)  # box: full extents; pillar: (radius, radius, height)
    grey: float = 0.5


class Lighting(msgspec.Struct, frozen=True, kw_only=True):
    gain: float = 1.0
    gradient: tuple[float, float] = (0.0, 0.0)  # brightness slope across x and y, as a share of the mean
    gamma: float = 1.0
    noise_sigma: float = 0.0
    light_dir: tuple[float, float, float] = (0.3, 0.2, 1.0)
    shadows: bool = False


class Plate(msgspec.Struct, frozen=True, kw_only=True):
    """A flat textured square on the floor: a landing pad, or a decoy pattern."""

    x: float
    y: float
    yaw: float = 0.0
    size_m: float = 0.5
    pattern: Literal["pad", "decoy_checker", "decoy_ring", "decoy_cross"] = "pad"


class Scene(msgspec.Struct, frozen=True, kw_only=True):
    seed: int
    uav: tuple[float, float, float, float]  # x, y, z (m), yaw (rad)
    c1_pitch_deg: float
    ugvs: tuple[Trajectory, ...] = ()
    obstacles: tuple[Obstacle, ...] = ()
    plates: tuple[Plate, ...] = ()
    floor: int = 0  # index into the world's floor texture set
    floor_grey: float = 1.0
    lighting: Lighting = msgspec.field(default_factory=Lighting)
