"""The topic registry: one place that names every Zenoh key, its type, nominal rate and publisher.

Keys are `uavugv/<vehicle>/<publisher>/<leaf>`: the vehicle id is a segment so that a fleet shares one network
(and one ground detector subscribes to `uavugv/*/camera/c1`).
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.messages import (
    CollisionRisk,
    Detections,
    Frame,
    HeadingEstimate,
    LandingStatus,
    MocapPose,
    ServiceStatus,
    Struct,
    VelocityCommand,
)

PREFIX = "uavugv"
MB = 1024 * 1024


@dataclass(frozen=True)
class Topic:
    name: str
    publisher: str  # the service that publishes it; `{service}` for per-service topics
    leaf: str
    type: type[Struct]
    rate_hz: float
    newest_only: bool = False  # subscribers keep only the newest sample (frames: never work on stale ones)
    max_bytes: int = 1 * MB  # payloads above this are dropped before decoding

    def key(self, vehicle: str = "*", service: str | None = None) -> str:
        publisher = self.publisher
        if publisher == "{service}":
            publisher = service or "*"
        return f"{PREFIX}/{vehicle}/{publisher}/{self.leaf}"


TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        Topic("frame_c1", "camera", "c1", Frame, 30.0, newest_only=True, max_bytes=16 * MB),
        Topic("frame_c2", "camera", "c2", Frame, 30.0, newest_only=True, max_bytes=16 * MB),
        Topic("detections", "detector", "detections", Detections, 30.0),
        Topic("heading", "heading", "estimate", HeadingEstimate, 30.0),
        Topic("collision", "collision", "risk", CollisionRisk, 30.0),
        Topic("landing", "landing", "pad", LandingStatus, 30.0),
        Topic("cmd_vel", "controller", "cmd_vel", VelocityCommand, 30.0),
        Topic("mocap", "mocap", "pose", MocapPose, 100.0),
        Topic("status", "{service}", "status", ServiceStatus, 1.0),
    )
}


def topic(name: str) -> Topic:
    try:
        return TOPICS[name]
    except KeyError:
        known = ", ".join(sorted(TOPICS))
        raise KeyError(f"unknown topic {name!r}; known topics: {known}") from None


def liveliness_key(vehicle: str, service: str) -> str:
    return f"{PREFIX}/{vehicle}/{service}/alive"


def parse_key(key: str) -> tuple[str, str, str] | None:
    """Split a concrete key into (vehicle, publisher, leaf); None when it is not one of ours."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != PREFIX:
        return None
    return parts[1], parts[2], parts[3]


def topic_for_key(key: str) -> Topic | None:
    parsed = parse_key(key)
    if parsed is None:
        return None
    _, publisher, leaf = parsed
    for t in TOPICS.values():
        if t.leaf == leaf and t.publisher in (publisher, "{service}"):
            return t
    return None
