"""What the gateway knows about the system, free of transport and HTTP.

`HealthBook` is written from Zenoh threads (liveliness events) and from the service loop (decoded statuses), and
read from the HTTP server's thread, so every access takes one lock and does nothing slow under it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import msgspec

from schemas.messages import ServiceStatus
from schemas.topics import TOPICS, parse_key


@dataclass
class _Entry:
    vehicle: str
    service: str
    alive: bool = False
    changed_s: float = 0.0
    status: ServiceStatus | None = None
    status_s: float = 0.0


def service_of(key: str) -> tuple[str, str] | None:
    """(vehicle, service) of a liveliness or status key, `uavugv/<vehicle>/<service>/<leaf>`."""
    parsed = parse_key(key)
    return None if parsed is None else (parsed[0], parsed[1])


class HealthBook:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._entries: dict[str, _Entry] = {}

    def _entry(self, vehicle: str, service: str) -> _Entry:
        name = f"{vehicle}/{service}"
        entry = self._entries.get(name)
        if entry is None:
            entry = self._entries[name] = _Entry(vehicle, service)
        return entry

    def update_liveliness(self, key: str, alive: bool, now_s: float) -> None:
        who = service_of(key)
        if who is None:
            return
        with self._lock:
            entry = self._entry(*who)
            if entry.alive != alive or entry.changed_s == 0.0:
                entry.changed_s = now_s
            entry.alive = alive

    def update_status(self, key: str, status: ServiceStatus, now_s: float) -> None:
        who = service_of(key)
        if who is None:
            return
        with self._lock:
            entry = self._entry(*who)
            entry.status = status
            entry.status_s = now_s

    def snapshot(self, now_s: float) -> dict[str, Any]:
        """The /health document: every service ever seen, whether its liveliness token is up, its last status."""
        with self._lock:
            entries = sorted(self._entries.items())
            services: dict[str, Any] = {}
            for name, e in entries:
                services[name] = {
                    "vehicle": e.vehicle,
                    "service": e.service,
                    "alive": e.alive,
                    "since_s": round(now_s - e.changed_s, 3) if e.changed_s else None,
                    "state": e.status.state if e.status is not None else None,
                    "status_age_s": round(now_s - e.status_s, 3) if e.status is not None else None,
                    "status": msgspec.to_builtins(e.status) if e.status is not None else None,
                }
        alive = sum(1 for s in services.values() if s["alive"])
        degraded = sum(1 for s in services.values() if s["alive"] and s["state"] == "degraded")
        return {
            "ok": alive == len(services) and degraded == 0,
            "alive": alive,
            "down": len(services) - alive,
            "degraded": degraded,
            "services": services,
        }


def registry() -> list[dict[str, Any]]:
    """The topic registry as JSON: one object per topic, keys with `*` where a vehicle or service goes."""
    return [
        {
            "name": t.name,
            "key": t.key("*"),
            "type": t.type.__name__,
            "rate_hz": t.rate_hz,
            "publisher": t.publisher,
            "newest_only": t.newest_only,
            "max_bytes": t.max_bytes,
        }
        for t in TOPICS.values()
    ]
