"""`uavugv topic`: list the registry; echo and hz, as real processes, show what a node publishes."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import pytest
from conftest import uavugv

from schemas import TOPICS, Frame, VelocityCommand
from services.runtime import Node, NodeSettings, Publisher
from services.tools import topic as topic_tool


def test_list_json_is_the_registry(capsys: pytest.CaptureFixture[str]) -> None:
    assert topic_tool.main(["list", "--json", "--vehicle", "uav2"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == list(TOPICS)
    cmd = next(r for r in rows if r["name"] == "cmd_vel")
    assert cmd["key"] == "uavugv/uav2/controller/cmd_vel" and cmd["type"] == "VelocityCommand"
    assert cmd["rate_hz"] == 30.0 and cmd["publisher"] == "controller"


def test_list_table_and_unknown_topic(capsys: pytest.CaptureFixture[str]) -> None:
    assert topic_tool.main(["list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["NAME", "KEY", "TYPE", "RATE_HZ", "PUBLISHER"]
    assert any(line.split()[:2] == ["cmd_vel", "uavugv/<vehicle>/controller/cmd_vel"] for line in out)
    assert topic_tool.main(["echo", "no_such_topic", "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "unknown topic" in capsys.readouterr().err


@contextmanager
def publishing(router: str, name: str, make: Callable[[Publisher[Any]], Any]) -> Iterator[dict[int, Any]]:
    """Publish `make(pub)` on topic `name` at ~50 Hz until the block ends; yields what was sent by seq."""
    sent: dict[int, Any] = {}
    stop = threading.Event()
    with Node("controller", NodeSettings(connect=[router]), install_signals=False) as node:
        pub = node.publisher(name)

        def loop() -> None:
            while not stop.is_set():
                msg = make(pub)
                sent[msg.header.seq] = msg
                pub.put(msg)
                stop.wait(0.02)  # pacing the publisher, not synchronising the test

        t = threading.Thread(target=loop)
        t.start()
        try:
            yield sent
        finally:
            stop.set()
            t.join(5)


def _cmd(pub: Publisher[Any]) -> VelocityCommand:
    h = pub.header()
    return VelocityCommand(
        header=h, frame_seq=h.seq, vx_mps=0.25, vy_mps=-0.5, vz_mps=0.0, yaw_rate_radps=0.1, state="hover", reason="t"
    )


def test_echo_count_prints_what_was_published(router: str) -> None:
    with publishing(router, "cmd_vel", _cmd) as sent:
        proc = uavugv(
            "topic", "echo", "cmd_vel", "--count", "3", "--json", "--connect", router,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    lines = [json.loads(line) for line in out.splitlines()]
    assert len(lines) == 3
    seqs = [line["message"]["header"]["seq"] for line in lines]
    assert seqs == sorted(seqs) and len(set(seqs)) == 3
    for line, seq in zip(lines, seqs, strict=True):
        assert line["key"] == "uavugv/uav1/controller/cmd_vel" and line["topic"] == "cmd_vel"
        assert line["message"] == msgspec.to_builtins(sent[seq])
        assert line["message"]["type"] == "cmd_vel" and line["message"]["state"] == "hover"


def _frame(pub: Publisher[Any]) -> Frame:
    return Frame(header=pub.header(), camera="c1", width=640, height=640, encoding="mono8", data=bytes(640 * 640))


def test_echo_by_key_shows_bytes_as_length_and_exits_on_sigterm(router: str) -> None:
    with publishing(router, "frame_c1", _frame):
        proc = uavugv(
            "topic", "echo", "uavugv/*/camera/c1", "--json", "--connect", router,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        try:
            assert proc.stdout is not None
            first = json.loads(proc.stdout.readline())
        finally:
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert first["topic"] == "frame_c1" and first["key"] == "uavugv/uav1/camera/c1"
    assert first["message"]["data"] == f"<{640 * 640} bytes>"
    assert first["message"]["width"] == 640 and first["message"]["intrinsics"] is None


def test_hz_reports_a_rate(router: str) -> None:
    with publishing(router, "cmd_vel", _cmd):
        proc = uavugv(
            "topic", "hz", "cmd_vel", "--count", "1", "--json", "--window", "2", "--connect", router,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    report = json.loads(out.splitlines()[-1])
    assert report["key"] == "uavugv/*/controller/cmd_vel"
    assert report["rate_hz"] > 0 and report["window"] >= 2 and report["refused"] == 0
