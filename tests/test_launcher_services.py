"""Every service that exists starts, shows up, and exits 0 within 2 s of SIGTERM.

Services are found by scanning services/*/main.py, so a new service is covered the day it lands; one that needs
arguments to start gets them from ARGS below.
"""

from __future__ import annotations

import signal
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import ROOT, _port_open, free_port, uavugv, wait_until

from services.runtime import NodeSettings
from services.runtime.transport import open_session

NOT_SERVICES = {"launcher", "tools", "common", "runtime"}  # packages with a main.py that are commands, not services
SERVICES = sorted(p.parent.name for p in (ROOT / "services").glob("*/main.py") if p.parent.name not in NOT_SERVICES)
SIGTERM_DEADLINE_S = 2.0


def _camera_args(tmp: Path) -> list[str]:
    for i in range(2):
        cv2.imwrite(str(tmp / f"{i}.png"), np.full((24, 32), 100 * i, np.uint8))
    return ["--source", str(tmp), "--loop", "--rate-hz", "5", "--width", "32", "--height", "24"]


# What each service needs to start here; anything not listed gets only the router to connect to.
ARGS: dict[str, Callable[[Path], list[str]]] = {
    "camera": _camera_args,
    "gateway": lambda tmp: ["--port", str(free_port())],
}


def test_services_are_discovered() -> None:
    assert {"camera", "gateway", "router"} <= set(SERVICES)


def _wait_alive(router: str, service: str, proc: subprocess.Popen[bytes], timeout: float) -> None:
    seen = threading.Event()
    with open_session(NodeSettings(connect=[router]).zenoh()) as session:
        sub = session.liveliness().declare_subscriber(f"uavugv/*/{service}/alive", lambda s: seen.set(), history=True)
        try:
            wait_until(lambda: seen.is_set() or proc.poll() is not None, timeout, f"{service}'s liveliness token")
        finally:
            sub.undeclare()
    if not seen.is_set():
        out = proc.stdout.read().decode() if proc.stdout else ""
        pytest.fail(f"{service} exited {proc.returncode} before coming up:\n{out[-3000:]}")


def _wait_alive_port(port: int, proc: subprocess.Popen[bytes]) -> None:
    wait_until(lambda: _port_open(port) or proc.poll() is not None, 15, "the router to listen")
    assert proc.poll() is None, "router exited before listening"


@pytest.mark.parametrize("service", SERVICES)
def test_service_exits_0_on_sigterm(service: str, router: str, tmp_path: Path) -> None:
    extra = ARGS[service](tmp_path) if service in ARGS else []
    if service == "router":
        port = free_port()
        proc = uavugv("router", "--listen", f"tcp/127.0.0.1:{port}", stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        ready: Callable[[], None] = lambda: _wait_alive_port(port, proc)  # noqa: E731
    else:
        proc = uavugv("run", service, "--connect", router, *extra, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        ready = lambda: _wait_alive(router, service, proc, 60)  # noqa: E731
    try:
        ready()
        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(SIGTERM_DEADLINE_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{service} still running {SIGTERM_DEADLINE_S} s after SIGTERM")
        assert code == 0, proc.stdout.read().decode()[-3000:] if proc.stdout else ""
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout:
            proc.stdout.close()
