"""`uavugv up` as a real process: starts a profile, skips services not written yet, restarts a killed service,
links a drone router to a ground router, and leaves nothing running after SIGTERM."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import httpx
import numpy as np
from conftest import free_port, uavugv, wait_until

from services.launcher.supervisor import Supervisor

PROFILES = """
[services.camera]
source = "camera"
args = ["--rate-hz", "5", "--width", "32", "--height", "24", "--loop"]

[services.sim]
source = "sim"

[services.gateway]

[services.nosuch]

[profiles]
test = ["camera", "sim", "gateway", "nosuch"]
drone = ["camera"]
ground = ["gateway"]
"""


class Up:
    """A launcher process whose merged output is read line by line on a thread."""

    def __init__(self, *args: str) -> None:
        self.proc = uavugv("up", *args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            self.lines.append(raw.decode(errors="replace").rstrip())

    def text(self) -> str:
        return "\n".join(self.lines)

    def pids(self, name: str | None = None) -> list[int]:
        who = re.escape(name) if name else r"\w+"
        pat = re.compile(r"started " + who + r" \(pid (\d+)\)")
        return [int(m.group(1)) for line in self.lines if (m := pat.search(line))]

    def wait_line(self, needle: str, timeout: float = 20.0) -> None:
        wait_until(lambda: any(needle in line for line in self.lines), timeout, f"{needle!r} in the launcher output")

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(15)
        self._reader.join(5)
        return code


@contextmanager
def up(*args: str) -> Iterator[Up]:
    u = Up(*args)
    try:
        yield u
    finally:
        if u.proc.poll() is None:
            u.proc.kill()
            u.proc.wait()


def _health(url: str) -> dict[str, Any] | None:
    try:
        r = httpx.get(f"{url}/health", timeout=1.0)
        return r.json() if r.status_code == 200 else None
    except httpx.HTTPError:
        return None


def _alive(url: str, name: str) -> dict[str, Any] | None:
    svc = ((_health(url) or {}).get("services") or {}).get(name)
    return svc if svc and svc["alive"] and svc["status"] else None


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _setup(tmp_path: Path) -> tuple[Path, Path]:
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(2):
        cv2.imwrite(str(frames / f"{i}.png"), np.full((24, 32), 100 * i, np.uint8))
    profiles = tmp_path / "profiles.toml"
    profiles.write_text(PROFILES)
    return profiles, frames


def test_profile_starts_restarts_and_stops(tmp_path: Path) -> None:
    profiles, frames = _setup(tmp_path)
    port, gw = free_port(), free_port()
    url = f"http://127.0.0.1:{gw}"
    with up(
        "--profiles",
        str(profiles),
        "--profile",
        "test",
        "--listen",
        f"tcp/127.0.0.1:{port}",
        "--gateway-port",
        str(gw),
        "--source",
        "camera",
        "--service-args",
        f"camera=--source {frames}",
    ) as u:
        u.wait_line(f"gateway: {url}")
        u.wait_line("skipping nosuch: services/nosuch/main.py does not exist")
        wait_until(lambda: _alive(url, "uav1/camera") and _alive(url, "uav1/gateway"), 30, "camera and gateway")
        assert u.pids("sim") == []  # a frame source other than --source never starts

        (first,) = u.pids("camera")
        killed_at = time.monotonic()
        os.kill(first, signal.SIGKILL)
        u.wait_line("camera crashed (signal SIGKILL)")
        wait_until(lambda: len(u.pids("camera")) == 2, 20, "camera restarted")
        assert "restart 1" in u.text()

        def fresh_camera() -> bool:
            svc = _alive(url, "uav1/camera")
            return bool(svc) and svc["status"]["uptime_s"] < time.monotonic() - killed_at  # type: ignore[index]

        wait_until(fresh_camera, 20, "the restarted camera in /health")
        children = u.pids()
        assert len(children) == 4  # router, camera, gateway, camera again
        assert u.stop() == 0
    assert "all stopped" in u.text()
    for pid in children:
        assert _gone(pid), f"pid {pid} still running after the launcher stopped"


def test_drone_router_links_to_ground(tmp_path: Path) -> None:
    profiles, frames = _setup(tmp_path)
    ground_port, drone_port, gw = free_port(), free_port(), free_port()
    url = f"http://127.0.0.1:{gw}"
    common = ["--profiles", str(profiles)]
    with up(
        *common, "--profile", "ground", "--listen", f"tcp/127.0.0.1:{ground_port}", "--gateway-port", str(gw)
    ) as ground:
        ground.wait_line("router up at")
        with up(
            *common,
            "--profile",
            "drone",
            "--listen",
            f"tcp/127.0.0.1:{drone_port}",
            "--connect",
            f"tcp/127.0.0.1:{ground_port}",
            "--vehicle",
            "uav2",
            "--source",
            "camera",
            "--service-args",
            f"camera=--source {frames}",
        ) as drone:
            drone.wait_line("gateway: not in profile 'drone'")
            # The camera talks only to the drone's router; the ground gateway sees it through the router link.
            wait_until(lambda: _alive(url, "uav2/camera"), 30, "the drone's camera in the ground /health")
            assert drone.stop() == 0
        assert ground.stop() == 0
    for pid in drone.pids() + ground.pids():
        assert _gone(pid)


def test_backoff_doubles_and_clean_exits_are_not_restarted(tmp_path: Path) -> None:
    now = [0.0]
    sup = Supervisor(cwd=tmp_path, backoff_min_s=0.5, backoff_max_s=2.0, stable_s=10.0, clock=lambda: now[0])
    crash = sup.add("crash", [sys.executable, "-c", "raise SystemExit(3)"])
    done = sup.add("done", [sys.executable, "-c", "raise SystemExit(0)"])
    bad = sup.add("bad", [sys.executable, "-c", "raise SystemExit(2)"])
    for child in sup.children:
        sup.start(child)
    backoffs = []
    for _ in range(5):
        for child in sup.children:
            if child.proc is not None:
                child.proc.wait(10)
        sup.poll()  # notices the exits and schedules the crash's restart
        backoffs.append(crash.backoff_s)
        now[0] = crash.restart_at_s or now[0]
        sup.poll()  # the restart is due: starts it again
    assert backoffs == [0.5, 1.0, 2.0, 2.0, 2.0]
    assert crash.restarts == 5 and done.restarts == 0 and bad.restarts == 0
    assert (done.final, bad.final) == ("finished", "bad settings")
    sup.stop()
    assert sup.running() == []


def test_a_taken_router_port_is_refused(tmp_path: Path) -> None:
    profiles, _ = _setup(tmp_path)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = uavugv(
            "up",
            "--profiles",
            str(profiles),
            "--profile",
            "ground",
            "--listen",
            f"tcp/127.0.0.1:{port}",
            "--gateway-port",
            str(free_port()),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        out = proc.communicate(timeout=30)[0].decode()
    assert proc.returncode == 1
    assert f"already in use: tcp/127.0.0.1:{port}" in out
    assert "started" not in out  # nothing was launched
