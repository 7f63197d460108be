"""The controller service over real Zenoh: commands for inputs, failsafe hover when they stop, live config."""

from __future__ import annotations

import signal
import subprocess
import threading

import pytest
from conftest import uavugv, wait_until

from schemas.messages import CollisionRisk, Header, HeadingEstimate, HeadingTarget, LandingStatus, VelocityCommand
from services.controller.settings import ControllerSettings
from services.runtime import Node, NodeSettings
from services.runtime.config import LiveConfig, get_config, set_config


def test_live_config_get_set_and_refuse(router: str) -> None:
    s = ControllerSettings(connect=[router])
    seen: list[ControllerSettings] = []
    with (
        Node("controller", s, install_signals=False) as node,
        Node("client", NodeSettings(connect=[router]), install_signals=False) as client,
        LiveConfig(node.session, node.vehicle, "controller", s, seen.append, node.wake) as live,
    ):
        t = threading.Thread(
            target=node.spin, args=(lambda now: live.serve(),), kwargs={"period_s": 0.05, "duration_s": 20}
        )
        t.start()
        try:
            got = wait_until(
                lambda: (r := get_config(client.session, "uav1", "controller")).get("ok") and r, 10, "config get"
            )
            assert got["settings"]["stale_age_s"] == 0.3  # type: ignore[index]
            ok = set_config(client.session, "uav1", "controller", {"yaw_kp": 3.5, "target": "nearest"})
            assert ok["ok"] is True and ok["settings"]["yaw_kp"] == 3.5
            assert seen and seen[-1].yaw_kp == 3.5
            bad = set_config(client.session, "uav1", "controller", {"max_vx_mps": 99.0})
            assert bad["ok"] is False and "max_vx_mps" in bad["error"]
            bad = set_config(client.session, "uav1", "controller", {"avoid_exit_prob": 0.95})
            assert bad["ok"] is False and "avoid_exit_prob" in bad["error"]
            bad = set_config(client.session, "uav1", "controller", {"nope": 1})
            assert bad["ok"] is False and "'nope'" in bad["error"]
            bad = set_config(client.session, "uav1", "controller", {"vehicle": "uav2"})
            assert bad["ok"] is False and "'vehicle'" in bad["error"]
            assert get_config(client.session, "uav1", "controller")["settings"]["max_vx_mps"] == 1.0
            assert live.changes == 1 and live.refused == 4
        finally:
            node.stop.set()
            node.wake.set()
            t.join(5)


def test_controller_process_commands_failsafe_and_sigterm(router: str) -> None:
    proc = uavugv(
        "run",
        "controller",
        "--connect",
        router,
        "--duration-s",
        "60",
        "--stale-age-s",
        "0.3",
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    cmds: list[VelocityCommand] = []
    try:
        with Node("feeder", NodeSettings(connect=[router]), install_signals=False) as n:
            inbox = n.subscribe("cmd_vel")
            pubs = {name: n.publisher(name) for name in ("heading", "collision", "landing")}
            seq = [0]

            def feed_and_collect(feed: bool = True) -> list[VelocityCommand]:
                if feed:
                    seq[0] += 1
                    k = seq[0]
                    tg = [HeadingTarget(track_id=1, heading_deg=20.0, area=0.01)]
                    pubs["heading"].put(HeadingEstimate(header=pubs["heading"].header(), frame_seq=k, targets=tg))
                    pubs["collision"].put(
                        CollisionRisk(header=pubs["collision"].header(), frame_seq=k, probability=0.0, steering=0.0)
                    )
                    pubs["landing"].put(
                        LandingStatus(header=pubs["landing"].header(), frame_seq=k, pad_visible=False, confidence=0.0)
                    )
                cmds.extend(m for _, m in inbox.drain())
                return cmds

            wait_until(
                lambda: any(c.state == "align" and c.yaw_rate_radps > 0 for c in feed_and_collect()),
                30,
                "an align command",
            )
            aligned = next(c for c in cmds if c.state == "align")
            assert aligned.frame_seq >= 1 and "target 1" in aligned.reason
            mark = len(cmds)
            wait_until(lambda: any(c.state == "hover" for c in feed_and_collect(False)[mark:]), 10, "failsafe hover")
            hover = next(c for c in cmds[mark:] if c.state == "hover")
            assert (hover.vx_mps, hover.vy_mps, hover.vz_mps, hover.yaw_rate_radps) == (0, 0, 0, 0)
            assert "stale" in hover.reason
            ok = set_config(n.session, "uav1", "controller", {"search_yaw_rate_radps": 0.1}, timeout_s=5)
            assert ok["ok"] is True
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_demo_status_leads_with_the_flight() -> None:
    from services.launcher.demo import flight_status

    services = {
        "uav1/controller": {
            "status": {"detail": "approach: target 1 at +0.42 deg", "metrics": {"heading_error_deg": 0.42}}
        },
        "uav1/sim": {"status": {"metrics": {"fps": 14.93}}},
    }
    assert flight_status(services) == "approach err=+0.42° 14.9fps"
    services["uav1/controller"]["status"] = {"detail": "hover: heading never received", "metrics": {}}
    assert flight_status(services) == "hover (heading never received) 14.9fps"
    stale = "heading invalid: last good 0.56 s ago > 0.50 s"  # the reason keeps its limit (cut at 40 it lost it)
    services["uav1/controller"]["status"] = {"detail": f"hover: {stale}", "metrics": {}}
    assert flight_status(services) == f"hover ({stale}) 14.9fps"
    services["uav1/controller"]["status"] = {"detail": "hover: " + "x" * 80, "metrics": {}}
    assert flight_status(services) == f"hover ({'x' * 57}...) 14.9fps"
    assert flight_status({"uav1/sim": services["uav1/sim"]}) == ""


def _msgs(seq: int, valid: bool = True) -> dict[str, object]:
    h = Header(stamp_ns=10**9 + seq, seq=seq, source="test", valid=valid)
    return {
        "heading": HeadingEstimate(header=h, frame_seq=seq),
        "collision": CollisionRisk(header=h, frame_seq=seq, probability=0.1, steering=0.0),
        "landing": LandingStatus(header=h, frame_seq=seq, pad_visible=False, confidence=0.0),
    }


def test_lockstep_frames_hand_over_whole_frames_and_drop_late_invalid_resends() -> None:
    from services.controller.main import LockstepFrames

    frames, req = LockstepFrames(), ["heading", "collision", "landing"]
    m0, m1 = _msgs(0), _msgs(1)
    assert frames.add(req, {"collision": m0["collision"], "landing": m0["landing"], "heading": None}) is None
    # A service slower than its staleness limit re-sends frame 0 marked invalid: the first answer stands.
    assert frames.add(req, {"collision": _msgs(0, valid=False)["collision"]}) is None
    got = frames.add(req, {"heading": m0["heading"]})
    assert got is not None and all(got[n].header.valid and got[n].frame_seq == 0 for n in req)
    # ...and an invalid re-send of frame 0 after it was handled is not taken for frame 1's answer.
    assert frames.add(req, _msgs(0, valid=False)) is None and frames.pending == {}
    got = frames.add(req, m1)
    assert got is not None and {got[n].frame_seq for n in req} == {1} and frames.done == 1
    # A restarted source counts from 0 again: its valid frames are taken.
    got = frames.add(req, _msgs(0))
    assert got is not None and frames.done == 0


def test_frames_clock_counts_sim_time_in_frames() -> None:
    from services.controller.main import _clock

    s = ControllerSettings(clock="frames", frame_period_s=0.05)
    sim: dict[str, float] = {}
    assert _clock(s, 123.0, {"heading": None}, sim) is None  # nothing seen yet
    assert _clock(s, 123.0, _msgs(40), sim) == pytest.approx(2.0)  # frame 40 at 20 fps: 2 s of sim time
    assert _clock(s, 999.0, {"heading": None}, sim) == pytest.approx(2.0)  # the wall clock does not move it
