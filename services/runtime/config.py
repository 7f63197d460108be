"""Live settings for any service: read and written over Zenoh, validated against the service's settings Struct.

    get: `uavugv/<vehicle>/<service>/config`      → {"ok": true, "service": ..., "settings": {...}}
    set: `uavugv/<vehicle>/<service>/config/set`  with a JSON object of changes as the query payload
                                                   → the same reply, or {"ok": false, "error": "setting 'x': ..."}

Queries are queued by the Zenoh callback and answered from the service's own loop (`serve()`), so a change is
applied between two steps, never in the middle of one. Transport settings (the NodeSettings fields: vehicle, mode,
endpoints...) only change with a restart, and a set that touches them is refused.
"""

from __future__ import annotations

import json
import threading
from collections import deque
from collections.abc import Callable
from types import TracebackType
from typing import Any, Generic, TypeVar

import msgspec
import zenoh

from schemas.topics import PREFIX
from services.runtime.settings import NodeSettings

S = TypeVar("S", bound=NodeSettings)
FIXED = frozenset(f.name for f in msgspec.structs.fields(NodeSettings))
MAX_PAYLOAD = 64 * 1024


def config_key(vehicle: str, service: str) -> str:
    return f"{PREFIX}/{vehicle}/{service}/config"


def _explain(exc: Exception) -> str:
    text = str(exc)
    if " - at `$." in text:
        msg, _, where = text.partition(" - at `$.")
        return f"setting {where.split('`')[0].split('[')[0]!r}: {msg}"
    if text.startswith("Object contains unknown field"):
        return f"unknown setting {text.split('`')[1]!r}"
    return text


def apply_changes(current: S, changes: object) -> S:
    """Validate `changes` (a mapping of setting → value) against `current`'s type; raise ValueError naming the
    setting on anything it cannot take."""
    if not isinstance(changes, dict):
        raise ValueError("a set takes a JSON object of setting: value")
    fixed = sorted(k for k in changes if k in FIXED and changes[k] != getattr(current, k))
    if fixed:
        raise ValueError(f"setting {fixed[0]!r} changes only with a restart")
    merged = msgspec.to_builtins(current)
    merged.update(changes)
    try:
        return msgspec.convert(merged, type(current))
    except msgspec.ValidationError as exc:
        raise ValueError(_explain(exc)) from None


class LiveConfig(Generic[S]):
    """Serves one node's settings. Call `serve()` from the node's loop; `on_change` gets each accepted value."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        service: str,
        settings: S,
        on_change: Callable[[S], None] | None = None,
        wake: threading.Event | None = None,
    ) -> None:
        self.settings = settings
        self.service = service
        self.key = config_key(vehicle, service)
        self._on_change = on_change
        self._wake = wake
        self._queue: deque[tuple[bool, Any]] = deque(maxlen=64)
        self.changes = 0
        self.refused = 0
        self._get = session.declare_queryable(self.key, lambda q: self._enqueue(False, q))
        self._set = session.declare_queryable(self.key + "/set", lambda q: self._enqueue(True, q))

    def __enter__(self) -> LiveConfig[S]:
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        while self._queue:
            self._queue.popleft()[1].drop()
        self._get.undeclare()
        self._set.undeclare()

    def _enqueue(self, is_set: bool, query: Any) -> None:
        # On a Zenoh thread: keep the query for the loop, nothing else.
        self._queue.append((is_set, query))
        if self._wake is not None:
            self._wake.set()

    def serve(self) -> bool:
        """Answer queued queries; True when the settings changed."""
        changed = False
        while self._queue:
            is_set, query = self._queue.popleft()
            try:
                reply = self._handle_set(query) if is_set else self._reply()
                changed = changed or (is_set and bool(reply["ok"]))
                query.reply(query.key_expr, json.dumps(reply))
            finally:
                query.drop()
        return changed

    def _reply(self, error: str | None = None) -> dict[str, Any]:
        if error is not None:
            return {"ok": False, "service": self.service, "error": error}
        return {"ok": True, "service": self.service, "settings": msgspec.to_builtins(self.settings)}

    def _handle_set(self, query: Any) -> dict[str, Any]:
        raw = b"" if query.payload is None else query.payload.to_bytes()
        try:
            if len(raw) > MAX_PAYLOAD:
                raise ValueError(f"payload over {MAX_PAYLOAD} bytes")
            new = apply_changes(self.settings, json.loads(raw or b"{}"))
        except (ValueError, RecursionError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            self.refused += 1
            return self._reply(str(exc))
        self.settings = new
        self.changes += 1
        if self._on_change is not None:
            self._on_change(new)
        return self._reply()


def _ask(session: zenoh.Session, selector: str, payload: bytes | None, timeout_s: float) -> dict[str, Any]:
    replies = session.get(selector, payload=payload, timeout=timeout_s)
    for reply in replies:
        if reply.ok is not None:
            data: dict[str, Any] = json.loads(reply.ok.payload.to_bytes())
            return data
        err = reply.err
        text = "error reply" if err is None else err.payload.to_bytes().decode(errors="replace")
        return {"ok": False, "error": text}
    return {"ok": False, "error": f"no reply on {selector} within {timeout_s} s"}


def get_config(session: zenoh.Session, vehicle: str, service: str, timeout_s: float = 2.0) -> dict[str, Any]:
    return _ask(session, config_key(vehicle, service), None, timeout_s)


def set_config(
    session: zenoh.Session, vehicle: str, service: str, changes: dict[str, Any], timeout_s: float = 2.0
) -> dict[str, Any]:
    return _ask(session, config_key(vehicle, service) + "/set", json.dumps(changes).encode(), timeout_s)
