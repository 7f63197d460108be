"""Every service that exists starts, shows up, and exits 0 on SIGTERM.

Services are found by scanning services/*/main.py, so a new service is covered the day it lands; one that needs
arguments to start gets them from ARGS below. All of them start at once (imports dominate, and they overlap),
then each test stops its own.
"""

from __future__ import annotations

import signal
import subprocess
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import ROOT, _port_open, free_port, uavugv, wait_until

from services.runtime import NodeSettings
from services.runtime.transport import open_session

NOT_SERVICES = {"launcher", "tools", "common", "runtime"}  # packages with a main.py that are commands, not services
SERVICES = sorted(p.parent.name for p in (ROOT / "services").glob("*/main.py") if p.parent.name not in NOT_SERVICES)
# Generous: this asks whether SIGTERM ends a service cleanly, not how fast; on a loaded 2-core CI box a dozen
# processes import torch at once and a prompt exit can still take seconds.
SIGTERM_DEADLINE_S = 15.0
START_TIMEOUT_S = 60.0


def _camera_args(tmp: Path) -> list[str]:
    for i in range(2):
        cv2.imwrite(str(tmp / f"{i}.png"), np.full((24, 32), 100 * i, np.uint8))
    return ["--source", str(tmp), "--loop", "--rate-hz", "5", "--width", "32", "--height", "24"]


# What each service needs to start here; anything not listed gets only the router to connect to.
ARGS: dict[str, Callable[[Path], list[str]]] = {
    "camera": _camera_args,
    "gateway": lambda tmp: ["--port", str(free_port())],
}


class Fleet:
    """One router, every service started against it, and who has shown its liveliness token."""

    def __init__(self, tmp: Path) -> None:
        self.port = free_port()
        self.router = f"tcp/127.0.0.1:{self.port}"
        self.alive: set[str] = set()
        self._lock = threading.Lock()
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.logs: dict[str, Path] = {}
        self.procs["_router"] = uavugv(
            "router", "--listen", self.router, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        wait_until(lambda: _port_open(self.port), 15, "the router to listen")
        self.session = open_session(NodeSettings(connect=[self.router]).zenoh())
        self.sub = self.session.liveliness().declare_subscriber("uavugv/*/*/alive", self._on_token, history=True)
        for name in SERVICES:
            if name == "router":
                port = free_port()
                self.router_port = port
                cmd = ["router", "--listen", f"tcp/127.0.0.1:{port}"]
            else:
                (tmp / name).mkdir()
                extra = ARGS[name](tmp / name) if name in ARGS else []
                cmd = ["run", name, "--connect", self.router, *extra]
            # To a file, not a pipe nobody reads: a full pipe would block a chatty service's writes, and its exit.
            self.logs[name] = tmp / f"{name}.log"
            with self.logs[name].open("wb") as log:
                self.procs[name] = uavugv(*cmd, stdout=log, stderr=subprocess.STDOUT)

    def output(self, name: str) -> str:
        return self.logs[name].read_text(errors="replace")[-3000:]

    def _on_token(self, sample: object) -> None:
        service = str(sample.key_expr).split("/")[2]  # type: ignore[attr-defined]
        with self._lock:
            self.alive.add(service)

    def ready(self, name: str) -> bool:
        if name == "router":
            return _port_open(self.router_port)
        with self._lock:
            return name in self.alive

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()
        for proc in reversed(self.procs.values()):
            if proc.poll() is None:
                proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    f = Fleet(tmp_path_factory.mktemp("services"))
    try:
        yield f
    finally:
        f.close()


def test_services_are_discovered() -> None:
    assert {"camera", "gateway", "router"} <= set(SERVICES)


@pytest.mark.parametrize("service", SERVICES)
def test_service_exits_0_on_sigterm(service: str, fleet: Fleet) -> None:
    proc = fleet.procs[service]
    wait_until(lambda: fleet.ready(service) or proc.poll() is not None, START_TIMEOUT_S, f"{service} to come up")
    if not fleet.ready(service):
        pytest.fail(f"{service} exited {proc.returncode} before coming up:\n{fleet.output(service)}")
    proc.send_signal(signal.SIGTERM)
    try:
        code = proc.wait(SIGTERM_DEADLINE_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{service} still running {SIGTERM_DEADLINE_S} s after SIGTERM:\n{fleet.output(service)}")
    assert code == 0, fleet.output(service)
