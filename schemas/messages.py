"""Every message that crosses the wire.

Schema changes are additive: new fields get defaults and go last, existing fields are never retyped. Every
float carries bounds, which is also what makes msgspec refuse NaN and infinities (a NaN fails every comparison).
Each Struct has an explicit tag, so a payload of the wrong type is refused by the topic's decoder.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

# Bounded scalar types. Bounds are wide where the physics allows, but always finite.
Stamp = Annotated[int, Meta(ge=0, le=2**63 - 1, description="nanoseconds since the Unix epoch")]
Seq = Annotated[int, Meta(ge=0, le=2**63 - 1)]
Name = Annotated[str, Meta(max_length=64, pattern=r"^[A-Za-z0-9_.\-]*$")]
Text = Annotated[str, Meta(max_length=512)]
Pixels = Annotated[float, Meta(ge=-1e5, le=1e5)]
Prob = Annotated[float, Meta(ge=0.0, le=1.0)]
Unit = Annotated[float, Meta(ge=-1.0, le=1.0)]
Degrees = Annotated[float, Meta(ge=-180.0, le=180.0)]
Metres = Annotated[float, Meta(ge=-1e4, le=1e4)]
Speed = Annotated[float, Meta(ge=-50.0, le=50.0, description="m/s")]
YawRate = Annotated[float, Meta(ge=-10.0, le=10.0, description="rad/s")]
Dim = Annotated[int, Meta(ge=1, le=8192)]
TrackId = Annotated[int, Meta(ge=-1, le=2**31 - 1, description="-1 while untracked")]
Finite = Annotated[float, Meta(ge=-1e12, le=1e12)]


class Struct(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=False):
    """Base of every wire type. Unknown fields are ignored so that a newer publisher (with additive fields) still
    talks to an older subscriber. Each wire type repeats `frozen=True, kw_only=True`: msgspec applies `kw_only`
    only to the fields a class itself defines, and mypy only sees `frozen` where it is written."""


class Header(Struct, frozen=True, kw_only=True, tag="header"):
    stamp_ns: Stamp
    seq: Seq
    source: Name
    valid: bool = True


class Intrinsics(Struct, frozen=True, kw_only=True, tag="intrinsics"):
    """Pinhole camera model in pixels, plus the mount pitch (positive = looking down)."""

    fx: Annotated[float, Meta(gt=0.0, le=1e5)]
    fy: Annotated[float, Meta(gt=0.0, le=1e5)]
    cx: Pixels
    cy: Pixels
    pitch_deg: Annotated[float, Meta(ge=-90.0, le=90.0)] = 0.0
    height_m: Metres = 0.0


class Frame(Struct, frozen=True, kw_only=True, tag="frame"):
    header: Header
    camera: Literal["c1", "c2"]
    width: Dim
    height: Dim
    encoding: Literal["mono8", "jpeg"]
    data: Annotated[bytes, Meta(max_length=16 * 1024 * 1024)]
    intrinsics: Intrinsics | None = None


class Box(Struct, frozen=True, kw_only=True, tag="box"):
    bbox_xyxy_px: tuple[Pixels, Pixels, Pixels, Pixels]
    confidence: Prob
    class_id: Annotated[int, Meta(ge=0, le=1000)] = 0
    track_id: TrackId = -1


class Detections(Struct, frozen=True, kw_only=True, tag="detections"):
    header: Header
    frame_seq: Seq
    width: Dim
    height: Dim
    boxes: Annotated[list[Box], Meta(max_length=256)] = []
    latency_ms: Annotated[float, Meta(ge=0.0, le=1e6)] = 0.0


class HeadingTarget(Struct, frozen=True, kw_only=True, tag="heading_target"):
    track_id: TrackId
    heading_deg: Degrees  # REP-103: positive = the UGV is to the left, turn left
    uncertainty_deg: Annotated[float, Meta(ge=0.0, le=360.0)] = 0.0
    bbox_xyxy_px: tuple[Pixels, Pixels, Pixels, Pixels] = (0.0, 0.0, 0.0, 0.0)
    area: Prob = 0.0  # box area over image area: a proxy for closeness
    # The box touches an image border: the UGV is cut off (its heading less sure) or it is not a UGV at all — a
    # near obstacle cut by the frame edge was the detector's false positive that stalled closed-loop trials.
    at_edge: bool = False
    # The track's smoothed detector score. A dark box obstacle scored 0.3-0.87 frame to frame (mean ~0.6) against
    # ~0.93 for the UGV beside it, and drew the UAV away from it for a whole trial. 1.0 where the source has no
    # score (simulator truth, older publishers).
    confidence: Prob = 1.0


class HeadingEstimate(Struct, frozen=True, kw_only=True, tag="heading"):
    header: Header
    frame_seq: Seq
    targets: Annotated[list[HeadingTarget], Meta(max_length=256)] = []


class CollisionRisk(Struct, frozen=True, kw_only=True, tag="collision"):
    header: Header
    frame_seq: Seq
    probability: Prob
    steering: Unit  # REP-103 sign: positive steers left


class LandingStatus(Struct, frozen=True, kw_only=True, tag="landing"):
    header: Header
    frame_seq: Seq
    pad_visible: bool
    confidence: Prob
    offset_x: Unit = 0.0  # pad centre from image centre, normalised to [-1, 1], +x right in the image
    offset_y: Unit = 0.0  # +y down in the image
    size: Prob = 0.0  # apparent pad width over image width


class VelocityCommand(Struct, frozen=True, kw_only=True, tag="cmd_vel"):
    """REP-103 body frame: x forward, y left, z up, yaw positive counter-clockwise."""

    header: Header
    frame_seq: Seq
    vx_mps: Speed
    vy_mps: Speed
    vz_mps: Speed
    yaw_rate_radps: YawRate
    state: Annotated[str, Meta(pattern=r"^[a-z]+$", max_length=32)]
    reason: Text = ""


class BodyPose(Struct, frozen=True, kw_only=True, tag="body_pose"):
    body: Name
    position_m: tuple[Metres, Metres, Metres]
    orientation_xyzw: tuple[Unit, Unit, Unit, Unit]


class MocapPose(Struct, frozen=True, kw_only=True, tag="mocap"):
    """One mocap sample: the 6-DoF pose of every tracked body, in the lab frame (z up)."""

    header: Header
    bodies: Annotated[list[BodyPose], Meta(max_length=256)] = []


class InputStatus(Struct, frozen=True, kw_only=True, tag="input_status"):
    age_s: Annotated[float, Meta(ge=-1.0, le=1e9, description="-1 when never received")]
    rate_hz: Annotated[float, Meta(ge=0.0, le=1e6)]
    fresh: bool


class ServiceStatus(Struct, frozen=True, kw_only=True, tag="status"):
    header: Header
    service: Name
    state: Literal["starting", "running", "degraded", "stopping"]
    uptime_s: Annotated[float, Meta(ge=0.0, le=1e9)]
    inputs: dict[Name, InputStatus] = {}
    counters: dict[Name, Annotated[int, Meta(ge=0)]] = {}
    metrics: dict[Name, Finite] = {}
    detail: Text = ""


WIRE_TYPES: tuple[type[Struct], ...] = (
    Frame,
    Detections,
    HeadingEstimate,
    CollisionRisk,
    LandingStatus,
    VelocityCommand,
    MocapPose,
    ServiceStatus,
)
