"""Wire types and the topic registry. Imports only msgspec and the standard library."""

from schemas.messages import (
    WIRE_TYPES,
    BodyPose,
    Box,
    CollisionRisk,
    Detections,
    Frame,
    Header,
    HeadingEstimate,
    HeadingTarget,
    InputStatus,
    Intrinsics,
    LandingStatus,
    MocapPose,
    ServiceStatus,
    VelocityCommand,
)
from schemas.topics import TOPICS, Topic, liveliness_key, topic, topic_for_key

__all__ = [
    "TOPICS",
    "WIRE_TYPES",
    "BodyPose",
    "Box",
    "CollisionRisk",
    "Detections",
    "Frame",
    "Header",
    "HeadingEstimate",
    "HeadingTarget",
    "InputStatus",
    "Intrinsics",
    "LandingStatus",
    "MocapPose",
    "ServiceStatus",
    "Topic",
    "VelocityCommand",
    "liveliness_key",
    "topic",
    "topic_for_key",
]
