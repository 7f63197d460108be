"""Wire types and the topic registry: round trips, the committed schema snapshot, refused values."""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterator
from typing import Any

import msgspec
import pytest
from refresh_snapshot import SNAPSHOT, snapshot_text

from schemas import (
    TOPICS,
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
    topic_for_key,
)
from schemas.messages import Struct
from schemas.topics import parse_key


def _header(seq: int = 7) -> Header:
    return Header(stamp_ns=1_700_000_000_000_000_000, seq=seq, source="test", valid=True)


BOX = Box(bbox_xyxy_px=(1.5, 2.5, 30.5, 40.5), confidence=0.9, class_id=0, track_id=3)

# One fully populated sample per wire type (every optional field set), so a round trip covers every field.
SAMPLES: dict[type[Struct], Struct] = {
    Frame: Frame(
        header=_header(),
        camera="c1",
        width=4,
        height=2,
        encoding="mono8",
        data=bytes(range(8)),
        intrinsics=Intrinsics(fx=500.5, fy=501.5, cx=2.5, cy=1.5, pitch_deg=20.5, height_m=1.5),
    ),
    Detections: Detections(
        header=_header(),
        frame_seq=6,
        width=640,
        height=640,
        boxes=[BOX],
        latency_ms=9.5,
    ),
    HeadingEstimate: HeadingEstimate(
        header=_header(),
        frame_seq=6,
        targets=[
            HeadingTarget(
                track_id=3,
                heading_deg=-12.5,
                uncertainty_deg=0.5,
                bbox_xyxy_px=(1.5, 2.5, 30.5, 40.5),
                area=0.25,
                confidence=0.875,
            )
        ],
    ),
    CollisionRisk: CollisionRisk(header=_header(), frame_seq=6, probability=0.25, steering=-0.5),
    LandingStatus: LandingStatus(
        header=_header(), frame_seq=6, pad_visible=True, confidence=0.75, offset_x=0.5, offset_y=-0.5, size=0.25
    ),
    VelocityCommand: VelocityCommand(
        header=_header(),
        frame_seq=6,
        vx_mps=0.5,
        vy_mps=-0.25,
        vz_mps=0.125,
        yaw_rate_radps=0.2,
        state="track",
        reason="ugv ahead",
    ),
    MocapPose: MocapPose(
        header=_header(),
        bodies=[BodyPose(body="uav1", position_m=(1.5, -2.5, 1.25), orientation_xyzw=(0.0, 0.0, 0.5, 0.5))],
    ),
    ServiceStatus: ServiceStatus(
        header=_header(),
        service="detector",
        state="running",
        uptime_s=12.5,
        inputs={"frame_c1": InputStatus(age_s=0.03, rate_hz=29.5, fresh=True)},
        counters={"frame_c1_received": 360},
        metrics={"latency_ms": 9.5},
        detail="ok",
    ),
}


def _tree(msg: Struct) -> Any:
    """The message as plain msgpack data (dicts, lists, bytes): what a hostile publisher could send instead."""
    return msgspec.msgpack.decode(msgspec.msgpack.encode(msg))


def _roundtrip(msg: Struct, tp: type[Struct]) -> Any:
    return msgspec.msgpack.Decoder(tp).decode(msgspec.msgpack.encode(msg))


def test_every_wire_type_has_a_sample_and_round_trips() -> None:
    assert set(SAMPLES) == set(WIRE_TYPES), "add a sample for each new wire type"
    for tp, msg in SAMPLES.items():
        assert _roundtrip(msg, tp) == msg, tp.__name__
        # And it validates against its own bounds (the constructor does not check them, decoding does).
        assert msgspec.convert(msgspec.to_builtins(msg), tp) == msg


def test_wire_types_are_frozen_keyword_only_and_explicitly_tagged() -> None:
    tags = []
    for tp in WIRE_TYPES:
        cfg = tp.__struct_config__
        assert cfg.frozen, tp.__name__
        params = inspect.signature(tp).parameters.values()
        assert all(p.kind is inspect.Parameter.KEYWORD_ONLY for p in params), tp.__name__
        assert isinstance(cfg.tag, str) and cfg.tag, f"{tp.__name__} needs an explicit tag"
        tags.append(cfg.tag)
    assert len(tags) == len(set(tags))


def test_schema_snapshot_is_current() -> None:
    assert SNAPSHOT.exists(), "run `.venv/bin/python -m tests.refresh_snapshot` and commit the file"
    assert SNAPSHOT.read_text() == snapshot_text(), (
        "a wire type changed: if on purpose, run `.venv/bin/python -m tests.refresh_snapshot` and commit the diff"
    )


def _numbers(node: Any, path: str) -> Iterator[tuple[str, dict[str, Any]]]:
    if isinstance(node, dict):
        if node.get("type") == "number":
            yield path, node
        for k, v in node.items():
            yield from _numbers(v, f"{path}/{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _numbers(v, f"{path}/{i}")


def test_every_float_in_the_schema_is_bounded() -> None:
    # Bounds are what make msgspec refuse NaN (it fails every comparison) and the infinities.
    _, components = msgspec.json.schema_components(WIRE_TYPES)
    numbers = list(_numbers(components, ""))
    assert numbers
    for path, node in numbers:
        assert "minimum" in node or "exclusiveMinimum" in node, path
        assert "maximum" in node or "exclusiveMaximum" in node, path


def _float_paths(node: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    if isinstance(node, float):
        yield path
    elif isinstance(node, dict):
        for k, v in node.items():
            yield from _float_paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _float_paths(v, (*path, i))


def _set(node: Any, path: tuple[Any, ...], value: float) -> None:
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nan_and_infinities_refused_in_every_float_field(bad: float) -> None:
    checked = 0
    for tp, msg in SAMPLES.items():
        decoder = msgspec.msgpack.Decoder(tp)
        for path in _float_paths(_tree(msg)):
            tree = _tree(msg)
            _set(tree, path, bad)
            with pytest.raises(msgspec.ValidationError):
                decoder.decode(msgspec.msgpack.encode(tree))
            checked += 1
    assert checked == 41  # every float field of every sample, nested and tuple ones included


def test_wrong_tag_refused() -> None:
    payload = msgspec.msgpack.encode(SAMPLES[Detections])
    for tp in WIRE_TYPES:
        if tp is not Detections:
            with pytest.raises(msgspec.ValidationError):
                msgspec.msgpack.Decoder(tp).decode(payload)
    tree = _tree(SAMPLES[CollisionRisk])
    tree["type"] = "landing"
    with pytest.raises(msgspec.ValidationError):
        msgspec.msgpack.Decoder(CollisionRisk).decode(msgspec.msgpack.encode(tree))


OUT_OF_RANGE: list[tuple[type[Struct], tuple[Any, ...], Any]] = [
    (Frame, ("camera",), "c3"),
    (Frame, ("encoding",), "rgb8"),
    (Frame, ("width",), 0),
    (Frame, ("height",), 9000),
    (Frame, ("data",), b"\x00" * (16 * 1024 * 1024 + 1)),
    (Frame, ("header", "seq"), -1),
    (Frame, ("header", "source"), "has space"),
    (Frame, ("intrinsics", "fx"), 0.0),
    (Detections, ("boxes", 0, "confidence"), 1.01),
    (Detections, ("boxes", 0, "track_id"), -2),
    (Detections, ("boxes",), [msgspec.to_builtins(BOX)] * 257),
    (HeadingEstimate, ("targets", 0, "heading_deg"), 180.5),
    (CollisionRisk, ("probability",), -0.01),
    (CollisionRisk, ("steering",), 1.5),
    (LandingStatus, ("offset_x",), -1.5),
    (VelocityCommand, ("vx_mps",), 50.5),
    (VelocityCommand, ("yaw_rate_radps",), -10.5),
    (VelocityCommand, ("state",), "Hover"),
    (VelocityCommand, ("state",), ""),
    (VelocityCommand, ("reason",), "x" * 513),
    (MocapPose, ("bodies", 0, "orientation_xyzw"), [0.0, 0.0, 0.0]),
    (ServiceStatus, ("state",), "crashed"),
    (ServiceStatus, ("counters", "frame_c1_received"), -1),
]


@pytest.mark.parametrize(("tp", "path", "value"), OUT_OF_RANGE, ids=lambda v: getattr(v, "__name__", None))
def test_value_ranges_enforced(tp: type[Struct], path: tuple[Any, ...], value: Any) -> None:
    tree = _tree(SAMPLES[tp])
    _set(tree, path, value)
    with pytest.raises(msgspec.ValidationError):
        msgspec.msgpack.Decoder(tp).decode(msgspec.msgpack.encode(tree))


def test_unknown_fields_are_ignored_for_additive_changes() -> None:
    tree = _tree(SAMPLES[CollisionRisk])
    tree["added_later"] = 1
    assert msgspec.msgpack.Decoder(CollisionRisk).decode(msgspec.msgpack.encode(tree)) == SAMPLES[CollisionRisk]


def test_velocity_command_has_exactly_the_issue_fields() -> None:
    names = [f.name for f in msgspec.structs.fields(VelocityCommand)]
    assert names[0] == "header"
    assert set(names) - {"header"} == {"frame_seq", "vx_mps", "vy_mps", "vz_mps", "yaw_rate_radps", "state", "reason"}
    assert len(names) == 8
    hover = msgspec.structs.replace(SAMPLES[VelocityCommand], state="hover", vx_mps=0.0)
    assert _roundtrip(hover, VelocityCommand).state == "hover"


def test_topic_registry() -> None:
    required = {"frame_c1", "frame_c2", "detections", "heading", "collision", "landing", "cmd_vel", "mocap", "status"}
    assert required <= set(TOPICS)
    keys = set()
    for name, t in TOPICS.items():
        assert t.name == name
        assert t.type in WIRE_TYPES, name
        assert t.rate_hz > 0 and t.publisher and t.leaf, name
        assert t.max_bytes > 0
        key = t.key("uav7", service="svc")
        vehicle, publisher, leaf = parse_key(key)
        assert vehicle == "uav7" and leaf == t.leaf, key
        assert key == key.lower() and " " not in key
        assert topic_for_key(key) is t, key
        keys.add(key)
    assert len(keys) == len(TOPICS)
    assert TOPICS["cmd_vel"].key("uav1") == "uavugv/uav1/controller/cmd_vel"
    assert TOPICS["frame_c1"].key() == "uavugv/*/camera/c1"
    assert TOPICS["frame_c1"].newest_only and TOPICS["frame_c1"].type is Frame
    # A frame at the largest size the schema allows fits under the frame topics' cap.
    assert TOPICS["frame_c1"].max_bytes >= 16 * 1024 * 1024


def test_no_two_topics_share_a_key() -> None:
    """A service's own status and its output must never collide (landing/status once did)."""
    from schemas.topics import TOPICS

    publishers = {t.publisher for t in TOPICS.values() if t.publisher != "{service}"}
    keys: dict[str, str] = {}
    for t in TOPICS.values():
        for service in publishers if t.publisher == "{service}" else {t.publisher}:
            key = t.key("uav1", service)
            assert key not in keys, f"{t.name} and {keys[key]} share {key}"
            keys[key] = t.name
