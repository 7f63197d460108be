"""The gateway as a real uvicorn process over real Zenoh: /health follows liveliness and statuses, /topics is the
registry. Plus the health book on its own."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from conftest import _port_open, free_port, stop, uavugv, wait_until

from schemas import TOPICS, Header, ServiceStatus
from services.gateway.core import HealthBook
from services.runtime import Node, NodeSettings


@pytest.fixture(scope="module")
def system() -> Iterator[tuple[str, str]]:
    """One router and one gateway for the module (each takes seconds to start): (router endpoint, gateway URL)."""
    rport, gport = free_port(), free_port()
    router = f"tcp/127.0.0.1:{rport}"
    rproc = uavugv("router", "--listen", router, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    gproc = None
    try:
        wait_until(lambda: _port_open(rport), 15, "router to listen")
        gproc = uavugv(
            "run",
            "gateway",
            "--connect",
            router,
            "--port",
            str(gport),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        url = f"http://127.0.0.1:{gport}"
        wait_until(lambda: _get(url, "/health") is not None, 30, "the gateway to serve")
        yield router, url
        assert stop(gproc) == 0
    finally:
        if gproc is not None and gproc.poll() is None:
            stop(gproc)
        stop(rproc)


def _get(url: str, path: str) -> Any:
    try:
        r = httpx.get(url + path, timeout=1.0)
    except httpx.HTTPError:
        return None
    return r.json() if r.status_code == 200 else None


def test_health_follows_a_live_service(system: tuple[str, str]) -> None:
    router, gateway = system
    with Node("probe", NodeSettings(connect=[router], vehicle="uav7"), install_signals=False) as node:
        node.metrics["answer"] = 42.0
        node._publish_status()  # what spin does once a second; here once, so the test need not wait a second

        def probe_seen() -> Any:
            h = _get(gateway, "/health")
            svc = (h or {}).get("services", {}).get("uav7/probe")
            return svc if svc and svc["alive"] and svc["status"] else None

        svc = wait_until(probe_seen, 10, "the probe in /health")
        assert svc["state"] == "running"  # type: ignore[index]
        assert svc["status"]["metrics"] == {"answer": 42.0}  # type: ignore[index]
        health = _get(gateway, "/health")
        assert health["services"]["uav1/gateway"]["alive"] is True
    # The node closed: its liveliness token goes, and /health says so.
    wait_until(lambda: _get(gateway, "/health")["services"]["uav7/probe"]["alive"] is False, 10, "probe down")
    health = _get(gateway, "/health")
    assert health["ok"] is False and health["down"] == 1


def test_topics_is_the_registry(system: tuple[str, str]) -> None:
    gateway = system[1]
    topics = _get(gateway, "/topics")
    assert [t["name"] for t in topics] == list(TOPICS)
    by_name = {t["name"]: t for t in topics}
    assert by_name["cmd_vel"]["key"] == "uavugv/*/controller/cmd_vel"
    assert by_name["frame_c1"]["type"] == "Frame" and by_name["frame_c1"]["newest_only"] is True
    assert by_name["status"]["key"] == "uavugv/*/*/status"


def test_gateway_refuses_a_busy_port(system: tuple[str, str]) -> None:
    router, gateway = system
    port = gateway.rsplit(":", 1)[1]
    proc = uavugv(
        "run", "gateway", "--connect", router, "--port", port, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "could not serve" in out.decode()


def test_health_book_aggregates() -> None:
    book = HealthBook()
    book.update_liveliness("uavugv/uav1/camera/alive", True, 1.0)
    book.update_liveliness("uavugv/uav1/detector/alive", True, 1.0)
    book.update_liveliness("not/ours", True, 1.0)
    status = ServiceStatus(
        header=Header(stamp_ns=1, seq=0, source="detector"), service="detector", state="degraded", uptime_s=3.0
    )
    book.update_status("uavugv/uav1/detector/status", status, 2.0)
    snap = book.snapshot(3.0)
    assert set(snap["services"]) == {"uav1/camera", "uav1/detector"}
    assert (snap["alive"], snap["down"], snap["degraded"], snap["ok"]) == (2, 0, 1, False)
    assert snap["services"]["uav1/detector"]["status_age_s"] == 1.0
    book.update_liveliness("uavugv/uav1/camera/alive", False, 4.0)
    snap = book.snapshot(5.0)
    assert snap["services"]["uav1/camera"]["alive"] is False and snap["services"]["uav1/camera"]["since_s"] == 1.0
