"""Hostile payloads delivered over real Zenoh are counted and dropped; the service keeps running."""

from __future__ import annotations

import math
import threading
from typing import Any

import msgspec
import zenoh
from conftest import free_port, wait_until

from schemas import Detections, Header, ServiceStatus, VelocityCommand
from services.runtime import Node, NodeSettings, ZenohOptions, encode, open_session


def encode_str(s: str) -> bytes:
    return msgspec.msgpack.encode(s)


def _cmd(seq: int, **kw: Any) -> VelocityCommand:
    fields: dict[str, Any] = dict(frame_seq=seq, vx_mps=0.5, vy_mps=0.0, vz_mps=0.0, yaw_rate_radps=0.0, state="zz")
    fields.update(kw)
    return VelocityCommand(header=Header(stamp_ns=1, seq=seq, source="attacker"), **fields)


def _malformed() -> list[tuple[str, bytes]]:
    valid = encode(_cmd(0))
    assert valid.count(b"\xa2zz") == 1
    wrong_types = dict(msgspec.msgpack.decode(valid), vx_mps="fast", header=[1, 2])
    deep = b"\x82" + encode_str("type") + encode_str("cmd_vel") + encode_str("junk") + b"\x91" * 200_000 + b"\xc0"
    return [
        ("garbage", b"\xff\x00\xc1 not msgpack at all"),
        ("truncated", valid[: len(valid) // 2]),
        (
            "wrong type",
            encode(Detections(header=Header(stamp_ns=1, seq=0, source="x"), frame_seq=0, width=1, height=1)),
        ),
        ("wrong field types", msgspec.msgpack.encode(wrong_types)),
        ("nan", encode(_cmd(0, vx_mps=math.nan))),
        ("inf", encode(_cmd(0, yaw_rate_radps=-math.inf))),
        ("invalid utf-8", valid.replace(b"\xa2zz", b"\xa2\xff\xfe")),
        ("deeply nested", deep),
        ("empty", b""),
    ]


def test_malformed_payloads_are_counted_and_never_crash(caplog: Any) -> None:
    port = free_port()
    settings = NodeSettings(
        mode="peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[], status_period_s=0.05, vehicle="uav1"
    )
    got: list[VelocityCommand] = []
    statuses: list[ServiceStatus] = []
    status_decoder = msgspec.msgpack.Decoder(ServiceStatus)
    errors: list[BaseException] = []

    with Node("victim", settings, install_signals=False) as node:
        inbox = node.subscribe("cmd_vel")

        def step(now: float) -> None:
            got.extend(msg for _, msg in inbox.drain())

        def spin() -> None:
            try:
                node.spin(step, period_s=0.05, duration_s=30)
            except BaseException as exc:  # the test fails below if the loop died
                errors.append(exc)

        loop = threading.Thread(target=spin)
        loop.start()
        opts = ZenohOptions(mode="peer", connect=(f"tcp/127.0.0.1:{port}",), multicast=False)
        try:
            with open_session(opts) as attacker:
                key = "uavugv/uav1/controller/cmd_vel"
                block = zenoh.CongestionControl.BLOCK
                attacker.declare_subscriber(
                    "uavugv/uav1/victim/status", lambda s: statuses.append(status_decoder.decode(s.payload.to_bytes()))
                )

                def probe() -> bool:
                    attacker.put(key, encode(_cmd(1)), congestion_control=block)
                    return bool(got)

                wait_until(probe, 15, "the victim to receive a probe")
                bad = _malformed()
                for _, payload in bad:
                    attacker.put(key, payload, congestion_control=block)
                attacker.put(key, b"\x00" * (inbox.topic.max_bytes + 1), congestion_control=block)
                attacker.put(key, encode(_cmd(99)), congestion_control=block)
                # Wait until every payload is accounted for (order is not relied on: right after two peers
                # connect, a large payload was seen to arrive after a small one sent behind it).
                wait_until(
                    lambda: (
                        any(m.frame_seq == 99 for m in got)
                        and inbox.codec.invalid + inbox.codec.oversized >= len(bad) + 1
                    ),
                    15,
                    "every payload to be received",
                )

                assert loop.is_alive() and not errors
                assert inbox.codec.invalid == len(bad)
                assert inbox.codec.oversized == 1
                assert got[-1] == _cmd(99)

                def status_counts() -> dict[str, int] | None:
                    for st in reversed(statuses):
                        c = st.counters
                        if c.get("cmd_vel_invalid") == len(bad) and c.get("cmd_vel_oversized") == 1:
                            return c
                    return None

                counters = wait_until(status_counts, 10, "a ServiceStatus with the counters")
                assert counters["cmd_vel_received"] >= len(bad) + 3  # type: ignore[index]  # probe + bad + oversized + 99
        finally:
            node.stop.set()
            loop.join(5)
    assert not loop.is_alive()
    assert "dropped undecodable payload" in caplog.text
    assert "over the" in caplog.text
