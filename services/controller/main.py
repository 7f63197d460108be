"""The controller service: heading, collision and landing in, cmd_vel out.

It publishes at once on each new heading (the frame-to-command path) and otherwise at `rate_hz`, so the failsafe
hover keeps going out when every input has stopped — an autopilot's own offboard timeout (PX4: 1 s) never has
to trip. Settings are served live at `uavugv/<vehicle>/controller/config`.
"""

from __future__ import annotations

import logging
from typing import Any

from schemas.messages import VelocityCommand
from services.controller.core import Controller
from services.controller.settings import ControllerSettings
from services.runtime import Node, load_settings
from services.runtime.config import LiveConfig

log = logging.getLogger("controller")


def _newest(inbox: Any) -> Any:
    items = inbox.drain()
    return items[-1][1] if items else None


def _clock(s: ControllerSettings, mono: float, got: dict[str, Any], sim: dict[str, float]) -> float | None:
    """The controller's `now`: monotonic, or (lockstep simulation) the newest input stamp seen (clock=stamps) or
    the newest frame's sim time, frame_seq x frame_period_s (clock=frames)."""
    if s.clock == "monotonic":
        return mono
    if s.clock == "frames":
        stamps = [m.frame_seq * s.frame_period_s for m in got.values() if m is not None]
    else:
        stamps = [m.header.stamp_ns / 1e9 for m in got.values() if m is not None]
    if stamps:
        sim["now"] = max(sim.get("now", 0.0), *stamps)
    return sim.get("now")


class LockstepFrames:
    """clock=stamps/frames: holds inputs until every required one carries the same frame_seq (messages on different
    keys may arrive in any order), then hands that frame over whole: one update and one command per frame, as
    inproc. The first message of a frame stands, and invalid ones for frames already handled are dropped: a service
    whose frames come slower than its staleness limit re-sends its last frame_seq marked invalid, which must not
    stand in for the next frame's answer (the sim service in lockstep on a slow machine)."""

    def __init__(self) -> None:
        self.pending: dict[str, Any] = {}
        self.done = -1  # the last frame handed over

    def add(self, require: list[str], got: dict[str, Any]) -> dict[str, Any] | None:
        for name, msg in got.items():
            if msg is None or (not msg.header.valid and msg.frame_seq <= self.done):
                continue
            held = self.pending.get(name)
            if held is None or msg.frame_seq != held.frame_seq:
                self.pending[name] = msg
        seqs = {self.pending[n].frame_seq for n in require if n in self.pending}
        if len(seqs) != 1 or any(n not in self.pending for n in require):
            return None
        self.done = seqs.pop()
        return {n: self.pending.pop(n, None) for n in ("heading", "collision", "landing")}


def main(argv: list[str] | None = None) -> int:
    settings = load_settings(ControllerSettings, "controller", argv, description=__doc__)
    ctl = Controller(settings)
    with Node("controller", settings) as node:
        stale_wall = settings.stale_age_s if settings.clock == "monotonic" else None
        inboxes = {
            # Wall-clock freshness for the status only in flight: a lockstep controller's time is the frames'.
            name: node.subscribe(name, max_age_s=stale_wall, newest_only=True)
            for name in ("heading", "collision", "landing")
        }
        pub = node.publisher("cmd_vel")
        due = {"next": 0.0}
        sim: dict[str, float] = {}
        lockstep = LockstepFrames()
        with LiveConfig(node.session, node.vehicle, "controller", settings, ctl.configure, node.wake) as live:

            def step(mono: float) -> None:
                if live.serve():
                    log.info("settings changed: %s", live.settings)
                got = {name: _newest(box) for name, box in inboxes.items()}
                for name, msg in got.items():
                    if msg is not None and stale_wall is not None:
                        node.freshness.seen(name, mono)
                s = ctl.s
                if s.clock != "monotonic":
                    frame = lockstep.add(list(s.require), got)
                    if frame is None:
                        return  # lockstep: a frame is complete when every required input of it is in
                    got = frame
                now = _clock(s, mono, got, sim)
                if now is None:
                    return
                cmd = ctl.update(now, got["heading"], got["collision"], got["landing"])
                fresh_heading = got["heading"] is not None
                if s.clock == "monotonic" and now < due["next"] and not (s.publish_on_input and fresh_heading):
                    return
                due["next"] = now + 1.0 / s.rate_hz
                pub.put(
                    VelocityCommand(
                        header=pub.header(),
                        frame_seq=cmd.frame_seq,
                        vx_mps=cmd.vx_mps,
                        vy_mps=cmd.vy_mps,
                        vz_mps=cmd.vz_mps,
                        yaw_rate_radps=cmd.yaw_rate_radps,
                        state=cmd.state,
                        reason=cmd.reason,
                    )
                )
                node.detail = f"{cmd.state}: {cmd.reason}"
                if cmd.heading_error_deg is not None:
                    node.metrics["heading_error_deg"] = cmd.heading_error_deg
                else:
                    node.metrics.pop("heading_error_deg", None)

            node.spin(step, period_s=1.0 / settings.rate_hz, duration_s=settings.duration_s)
    return 0
