"""The closed loop's `zenoh` transport: the controller runs as a real process behind a real router, in lockstep.

The evaluator keeps the world and the perception stack (models or truth, as inproc) and plays the other services:
for frame k it puts landing, collision and heading on their Zenoh keys, stamped with the simulation time, then
waits for the cmd_vel that carries frame_seq k before it steps the world. The controller runs with
`clock=frames` (time is frame_seq / fps, as behind the sim service in lockstep: `uavugv demo`), so its filters
and failsafe see simulation time, not the wall clock of a lockstep run. A fresh
controller process starts for every trial (a clean state machine), which costs a few seconds per trial.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path
from typing import Any

import msgspec

from schemas.messages import CollisionRisk, Header, HeadingEstimate, LandingStatus, Struct
from schemas.topics import topic
from services.controller.core import Command
from services.controller.settings import ControllerSettings
from services.runtime.codec import Codec, encode
from services.runtime.config import FIXED
from services.runtime.transport import ZenohOptions, open_session

ROOT = Path(__file__).resolve().parents[2]
TARGET = re.compile(r"^target (-?\d+) at ([-+]?\d+(?:\.\d+)?) deg")


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _restamp(msg: Struct, stamp_ns: int, seq: int) -> Any:
    header = msgspec.structs.replace(msg.header, stamp_ns=stamp_ns, seq=seq)  # type: ignore[attr-defined]
    return msgspec.structs.replace(msg, header=header, frame_seq=seq)


class ZenohController:
    def __init__(
        self, settings: ControllerSettings, logs: Path, fps: float, vehicle: str = "uav1", timeout_s: float = 5.0
    ):
        self.vehicle, self.timeout_s, self.logs = vehicle, timeout_s, logs
        logs.mkdir(parents=True, exist_ok=True)
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.router = subprocess.Popen(
            [sys.executable, "-m", "services.cli", "router", "--listen", self.endpoint],
            cwd=ROOT,
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 30.0
        while not _port_open(port):
            if time.monotonic() > deadline:
                raise RuntimeError("router did not start")
            time.sleep(0.05)
        conf = {k: v for k, v in msgspec.to_builtins(settings).items() if k not in FIXED}
        conf.update(clock="frames", frame_period_s=1.0 / fps, publish_on_input=True)
        self._conf = tempfile.NamedTemporaryFile("w", suffix=".json", delete=False)  # noqa: SIM115
        json.dump(conf, self._conf)
        self._conf.close()
        self.session = open_session(ZenohOptions(connect=(self.endpoint,)))
        self.pubs = {
            n: self.session.declare_publisher(topic(n).key(vehicle)) for n in ("landing", "collision", "heading")
        }
        self.cmds: deque[tuple[float, bytes]] = deque()
        self.status: deque[bytes] = deque()
        self._subs = [
            self.session.declare_subscriber(
                topic("cmd_vel").key(vehicle), lambda s: self.cmds.append((time.perf_counter(), s.payload.to_bytes()))
            ),
            self.session.declare_subscriber(
                topic("status").key(vehicle, "controller"), lambda s: self.status.append(s.payload.to_bytes())
            ),
        ]
        self.codec: Codec[Any] = Codec(topic("cmd_vel"))
        self.proc: subprocess.Popen[bytes] | None = None

    def new_trial(self) -> None:
        self._stop_controller()
        self.status.clear()
        log = open(self.logs / "controller.log", "ab")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "services.cli",
                "run",
                "controller",
                "--connect",
                self.endpoint,
                "--config",
                self._conf.name,
                "--log-level",
                "warning",
            ],
            cwd=ROOT,
            env=self.env,
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
        log.close()
        deadline = time.monotonic() + 60.0
        # Up (a status) and subscribed (every input publisher matched), so the first frame's inputs are not lost.
        while not self.status or not all(p.matching_status.matching for p in self.pubs.values()):
            if time.monotonic() > deadline or self.proc.poll() is not None:
                raise RuntimeError(f"the controller process did not come up (see {self.logs}/controller.log)")
            time.sleep(0.02)
        self._handshake(deadline)

    def _handshake(self, deadline: float) -> None:
        """Frame 0, all inputs marked invalid, until its command (a hover) comes back: every route works both
        ways before the trial's first real frame, which would otherwise risk meeting a half-declared route."""
        h = Header(stamp_ns=0, seq=0, source="closedloop", valid=False)
        probe = [
            ("landing", LandingStatus(header=h, frame_seq=0, pad_visible=False, confidence=0.0)),
            ("collision", CollisionRisk(header=h, frame_seq=0, probability=1.0, steering=0.0)),
            ("heading", HeadingEstimate(header=h, frame_seq=0)),
        ]
        while time.monotonic() < deadline:
            for name, msg in probe:
                self.pubs[name].put(encode(msg))
            retry = time.monotonic() + 0.25
            while time.monotonic() < retry:
                if self.cmds:
                    self.cmds.clear()  # the hover for frame 0: the loop is closed
                    return
                time.sleep(0.002)
        raise RuntimeError("the controller process never answered")

    def decide(
        self, now: float, est: HeadingEstimate, risk: CollisionRisk, landing: LandingStatus, k: int
    ) -> tuple[Command, float]:
        """Put frame k's inputs, wait for its command; (command, seconds from the first put to its arrival)."""
        # Frames count from 1 on the wire: a controller that has heard nothing yet reports frame_seq 0.
        stamp, seq = int(round(now * 1e9)), k + 1
        inputs = (("landing", landing), ("collision", risk), ("heading", est))
        payloads = [(n, encode(_restamp(m, stamp, seq))) for n, m in inputs]
        t0 = time.perf_counter()
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            # Put (again, after 0.25 s without an answer: the very first puts of a trial can beat the
            # subscriber's declaration through the router), then wait for the command of this frame.
            for name, payload in payloads:
                self.pubs[name].put(payload)
            retry = time.monotonic() + 0.25
            while time.monotonic() < min(retry, deadline):
                while self.cmds:
                    t, raw = self.cmds.popleft()
                    m = self.codec.decode(raw)
                    if m is not None and m.frame_seq == seq:
                        return self._command(m), t - t0
                time.sleep(0.0005)
        raise RuntimeError(f"no command for frame {k} within {self.timeout_s} s")

    @staticmethod
    def _command(m: Any) -> Command:
        hit = TARGET.match(m.reason)  # the controller names its target and error in the reason
        return Command(
            m.vx_mps,
            m.vy_mps,
            m.vz_mps,
            m.yaw_rate_radps,
            m.state,
            m.reason,
            m.frame_seq - 1,
            float(hit.group(2)) if hit else None,
            int(hit.group(1)) if hit else None,
        )

    def _stop_controller(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None

    def close(self) -> None:
        self._stop_controller()
        for s in self._subs:
            s.undeclare()
        for p in self.pubs.values():
            p.undeclare()
        self.session.close()
        self.router.send_signal(signal.SIGTERM)
        try:
            self.router.wait(10)
        except subprocess.TimeoutExpired:
            self.router.kill()
            self.router.wait()
        Path(self._conf.name).unlink(missing_ok=True)
