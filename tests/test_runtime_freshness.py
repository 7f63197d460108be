"""Input freshness: stale inputs are reported stale, and a node with a stale input says it is degraded."""

from __future__ import annotations

import threading

import msgspec
import zenoh
from conftest import free_port, wait_until

from schemas import InputStatus, ServiceStatus
from services.runtime import Freshness, Node, NodeSettings, ZenohOptions, open_session


def test_freshness_marks_stale_inputs() -> None:
    f = Freshness()
    f.track("frame_c1", max_age_s=0.5)
    f.track("mocap", max_age_s=0.1)
    assert f.age("frame_c1", 0.0) is None and not f.fresh("frame_c1", 0.0)  # never received: stale
    assert f.stale(0.0) == ["frame_c1", "mocap"] and not f.all_fresh(0.0)
    assert f.report(0.0)["frame_c1"] == InputStatus(age_s=-1.0, rate_hz=0.0, fresh=False)

    for i in range(11):  # 10 Hz
        f.seen("frame_c1", 10.0 + i * 0.1)
        f.seen("mocap", 10.0 + i * 0.1)
    now = 11.0
    assert f.all_fresh(now) and f.stale(now) == []
    assert abs(f.report(now)["frame_c1"].rate_hz - 10.0) < 1e-6
    assert f.fresh("frame_c1", now + 0.5) and not f.fresh("frame_c1", now + 0.51)
    assert f.stale(now + 0.2) == ["mocap"] and not f.all_fresh(now + 0.2)
    report = f.report(now + 0.2)
    assert report["mocap"].fresh is False and abs(report["mocap"].age_s - 0.2) < 1e-9
    # The report always validates against its wire type, whatever the ages.
    msgspec.convert(msgspec.to_builtins(f.report(now + 1e12)), dict[str, InputStatus])


def test_node_status_degraded_while_an_input_is_stale() -> None:
    port = free_port()
    s = NodeSettings(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[], status_period_s=0.05)
    decoder = msgspec.msgpack.Decoder(ServiceStatus)
    seen: list[ServiceStatus] = []
    with Node("watcher", s, install_signals=False) as node:
        node.subscribe("mocap", max_age_s=0.2)
        loop = threading.Thread(target=node.spin, args=(lambda now: None,), kwargs={"duration_s": 20})
        loop.start()
        try:
            opts = ZenohOptions(mode="peer", connect=(f"tcp/127.0.0.1:{port}",))
            with open_session(opts) as probe:
                sub: zenoh.Subscriber[None] = probe.declare_subscriber(
                    "uavugv/uav1/watcher/status", lambda smp: seen.append(decoder.decode(smp.payload.to_bytes()))
                )
                st = wait_until(lambda: seen and seen[-1], 10, "a status")
                assert st.state == "degraded"  # type: ignore[union-attr]
                assert st.inputs["mocap"] == InputStatus(age_s=-1.0, rate_hz=0.0, fresh=False)  # type: ignore[union-attr]
                assert st.service == "watcher" and st.header.source == "watcher"  # type: ignore[union-attr]
                sub.undeclare()
        finally:
            node.stop.set()
            loop.join(5)
