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
    """The controller's `now`: monotonic, or (clock=stamps, lockstep simulation) the newest input stamp seen."""
    if s.clock == "monotonic":
        return mono
    stamps = [m.header.stamp_ns / 1e9 for m in got.values() if m is not None]
    if stamps:
        sim["now"] = max(sim.get("now", 0.0), *stamps)
    return sim.get("now")


def _lockstep_frame(s: ControllerSettings, got: dict[str, Any], pending: dict[str, Any]) -> dict[str, Any] | None:
    """clock=stamps: hold inputs until every required one carries the same frame_seq (messages on different keys
    may arrive in any order), then hand that frame over whole: one update and one command per frame, as inproc."""
    for name, msg in got.items():
        if msg is not None:
            pending[name] = msg
    seqs = {pending[n].frame_seq for n in s.require if n in pending}
    if len(seqs) != 1 or any(n not in pending for n in s.require):
        return None
    frame = {n: pending.pop(n, None) for n in ("heading", "collision", "landing")}
    return frame


def main(argv: list[str] | None = None) -> int:
    settings = load_settings(ControllerSettings, "controller", argv, description=__doc__)
    ctl = Controller(settings)
    with Node("controller", settings) as node:
        inboxes = {
            name: node.subscribe(name, max_age_s=settings.stale_age_s, newest_only=True)
            for name in ("heading", "collision", "landing")
        }
        pub = node.publisher("cmd_vel")
        due = {"next": 0.0}
        sim: dict[str, float] = {}
        pending: dict[str, Any] = {}
        with LiveConfig(node.session, node.vehicle, "controller", settings, ctl.configure, node.wake) as live:

            def step(mono: float) -> None:
                if live.serve():
                    log.info("settings changed: %s", live.settings)
                got = {name: _newest(box) for name, box in inboxes.items()}
                for name, msg in got.items():
                    if msg is not None:
                        node.freshness.seen(name, mono)
                s = ctl.s
                if s.clock == "stamps":
                    frame = _lockstep_frame(s, got, pending)
                    if frame is None:
                        return  # lockstep: a frame is complete when every required input of it is in
                    got = frame
                now = _clock(s, mono, got, sim)
                if now is None:
                    return
                cmd = ctl.update(now, got["heading"], got["collision"], got["landing"])
                fresh_heading = got["heading"] is not None
                if s.clock != "stamps" and now < due["next"] and not (s.publish_on_input and fresh_heading):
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
