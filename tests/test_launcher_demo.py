"""`uavugv demo --duration` runs the pipeline that exists, prints the gateway and a status line, and summarises."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import cv2
from conftest import free_port, uavugv

from services.launcher.demo import status_line, synthetic_clip

LIGHT_PROFILES = """
[services.camera]
source = "camera"
[services.gateway]
[profiles]
all = ["camera", "gateway"]
"""


def test_synthetic_clip_is_readable(tmp_path: Path) -> None:
    path = synthetic_clip(tmp_path / "clip.avi", frames=12, width=64, height=48)
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == 12


def test_demo_runs_for_a_duration_and_summarises(tmp_path: Path) -> None:
    clip = synthetic_clip(tmp_path / "clip.avi", frames=30, width=64, height=48)
    gw = free_port()
    proc = uavugv(
        "demo",
        "--duration",
        "6",
        "--video",
        str(clip),
        "--rate-hz",
        "10",
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--gateway-port",
        str(gw),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    out = proc.communicate(timeout=60)[0].decode()
    assert proc.returncode == 0, out
    assert f"gateway: http://127.0.0.1:{gw}" in out
    assert "demo ran" in out and "all stopped" in out
    m = re.search(r"camera\s+restarts=0 end=stopped frame_c1_sent=(\d+)", out)
    assert m and int(m.group(1)) > 0, out


def test_status_line_names_each_service() -> None:
    health = {
        "alive": 1,
        "services": {
            "uav1/camera": {"alive": True, "state": "running", "status": {"metrics": {"fps": 29.96}}},
            "uav1/gateway": {"alive": False, "state": "running", "status": None},
        },
    }
    assert status_line(3.0, health) == "[    3s] 1/2 alive | camera:running 30.0fps | gateway:down"
    line = status_line(3.0, health, expected=("camera", "gateway", "detector"))
    assert line == "[    3s] 1/3 alive | camera:running 30.0fps | gateway:down | detector:starting"
    assert "waiting for the gateway" in status_line(0.0, None)


def test_lockstep_demo_gives_the_controller_the_frame_clock() -> None:
    from services.launcher.demo import flight_status
    from services.launcher.main import clock_args

    args = clock_args("lockstep", 15.0)
    assert args["sim"] == [
        "--clock",
        "lockstep",
        "--fps",
        "15",
        "--lockstep-max-speed",
        "1",
        "--lockstep-timeout-s",
        "5",
    ]
    ctl = args["controller"]
    assert ctl[:2] == ["--clock", "frames"] and abs(float(ctl[3]) - 1 / 15) < 1e-9
    assert args["heading"] == ["--stale-age-s", "5"] and args["landing"] == args["collision"] == ["--max-age-s", "5"]
    assert clock_args("realtime", 30.0) == {"sim": ["--clock", "realtime", "--fps", "30"]}
    services = {
        "uav1/controller": {"status": {"detail": "align: target 1", "metrics": {}}},
        "uav1/sim": {"status": {"metrics": {"fps": 3.61, "speed": 0.241}}},
    }
    assert flight_status(services) == "align 3.6fps sim x0.24"


def test_realtime_demo_warns_when_the_stack_cannot_keep_up() -> None:
    from services.launcher.demo import slow_stack_warning

    health = {"services": {"uav1/sim": {"status": {"metrics": {"fps": 3.6}}}}}
    warning = slow_stack_warning(health, 15.0)
    assert warning is not None and "3.6 of 15 frames/s" in warning
    health["services"]["uav1/sim"]["status"]["metrics"]["fps"] = 14.8
    assert slow_stack_warning(health, 15.0) is None
    assert slow_stack_warning(None, 15.0) is None and slow_stack_warning({"services": {}}, 15.0) is None


def test_demo_closes_the_loop_on_the_simulated_lab_in_lockstep() -> None:
    """The README's first command, whole: router, sim in lockstep, every service with its shipped model, the
    controller on the frames clock. The loop is closed once the controller has answered frames; no service may
    have crashed on the way (a lockstep controller once crash-looped on a freshness key, commands 0)."""
    proc = uavugv(
        "demo",
        "--duration",
        "45",
        "--listen",
        f"tcp/127.0.0.1:{free_port()}",
        "--gateway-port",
        str(free_port()),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    out = proc.communicate(timeout=120)[0].decode()
    assert proc.returncode == 0, out
    summary = out[out.index("demo ran") :]
    for name in ("sim", "detector", "heading", "collision", "landing", "controller", "gateway"):
        assert re.search(rf"^\s+{name}\s+restarts=0 end=stopped", summary, re.M), summary
    m = re.search(r"controller\s+restarts=0 end=stopped cmd_vel_sent=(\d+)", summary)
    assert m and int(m.group(1)) >= 1, summary
    assert re.search(r"^  flight at the end: .*sim x", summary, re.M), summary
    assert re.search(r"^  flight: \S+ \d+s", summary, re.M), summary


def test_up_takes_the_clock_and_lets_service_args_override_it() -> None:
    import argparse

    from services.launcher.main import add_up_args, options_from

    p = argparse.ArgumentParser()
    add_up_args(p)
    realtime = options_from(p.parse_args([]))
    assert realtime.clock_args == {"sim": ["--clock", "realtime", "--fps", "15"]}  # up: a flight's clock
    opts = options_from(p.parse_args(["--clock", "lockstep", "--service-args", "controller=--stale-age-s 0.5"]))
    assert opts.clock_args["controller"][:2] == ["--clock", "frames"]
    assert opts.service_args["controller"] == ["--stale-age-s", "0.5"]  # goes after the clock's: it wins
    assert options_from(p.parse_args(["--source", "camera", "--clock", "lockstep"])).clock_args == {}


def test_timeline_keeps_each_state_change_with_its_times() -> None:
    from services.launcher.demo import Timeline

    def health(state: str, sim_s: float | None) -> dict[str, object]:
        services: dict[str, object] = {"uav1/controller": {"status": {"detail": f"{state}: why", "metrics": {}}}}
        if sim_s is not None:
            services["uav1/sim"] = {"status": {"metrics": {"sim_time_s": sim_s}}}
        return {"services": services}

    t = Timeline()
    t.observe(None, 1.0)  # no gateway yet
    t.observe({"services": {"uav1/controller": {"status": {"detail": "", "metrics": {}}}}}, 3.0)  # nothing sent yet
    t.observe(health("hover", None), 5.2)
    for wall, sim in ((11.0, 0.4), (12.0, 0.6), (41.3, 6.1)):
        t.observe(health("align" if wall < 40 else "approach", sim), wall)
    t.observe(health("approach", 7.0), 45.0)
    assert t.text() == "hover 5s -> align 11s (sim 0.4s) -> approach 41s (sim 6.1s)"
