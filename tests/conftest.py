"""Shared fixtures: a real Zenoh router on a free loopback port, and a condition waiter (never fixed sleeps)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_until(cond: Callable[[], object], timeout: float = 10.0, what: str = "condition") -> object:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


def uavugv(*args: str, **kw: object) -> subprocess.Popen[bytes]:
    """Start `uavugv ARGS` as a real process (python -m, so it works without the console script on PATH)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "services.cli", *args], cwd=ROOT, env=env, **kw)  # type: ignore[call-overload]


def stop(proc: subprocess.Popen[bytes], timeout: float = 5.0) -> int | None:
    """SIGTERM, then wait; a process still running after `timeout` is killed and None returned (never a code)."""
    proc.terminate()
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def router() -> Iterator[str]:
    """A router process; yields its endpoint, e.g. tcp/127.0.0.1:40123."""
    port = free_port()
    proc = uavugv("router", "--listen", f"tcp/127.0.0.1:{port}", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: _port_open(port), 15, "router to listen")
        yield f"tcp/127.0.0.1:{port}"
    finally:
        stop(proc)
