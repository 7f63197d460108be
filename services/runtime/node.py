"""The thin loop every service shares: one Zenoh session, typed publishers and inboxes, liveliness, status.

Zenoh callbacks only copy the payload into an inbox and wake the main loop; decoding and all work happen on
the service's own thread, so a slow service never blocks Zenoh and a bad payload never reaches a callback's
exception path. Frames use newest-only inboxes: a service that falls behind skips to the latest frame.
"""

from __future__ import annotations

import faulthandler
import logging
import math
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any, Generic, TypeVar

import zenoh

from schemas.messages import Header, ServiceStatus, Struct
from schemas.topics import Topic, liveliness_key, topic
from services.runtime.codec import Codec, encode
from services.runtime.freshness import Freshness
from services.runtime.settings import NodeSettings
from services.runtime.transport import open_session

T = TypeVar("T", bound=Struct)
log = logging.getLogger(__name__)
FIFO_DEPTH = 256
# After a stop signal: how long the loop and the Zenoh teardown may take before the process leaves without them.
# Below the launcher's 3 s before SIGKILL, so a stuck stop still prints its stacks and exits on its own; a normal
# stop takes milliseconds. No service writes anything at exit that this could cut short.
STOP_GRACE_S = 2.5


def _ignore(signum: int, frame: FrameType | None) -> None:
    """The Python-level handler: the work is done by Node._watch, which the C-level handler wakes."""


class Inbox(Generic[T]):
    def __init__(self, topic_: Topic, depth: int, wake: threading.Event) -> None:
        self.topic = topic_
        self.codec: Codec[T] = Codec(topic_)
        self._queue: deque[tuple[str, bytes]] = deque(maxlen=depth)
        self._wake = wake
        self.overwritten = 0  # samples replaced before the loop took them (newest-only) or FIFO overflow
        self.received = 0

    def on_sample(self, sample: zenoh.Sample) -> None:
        # Runs on a Zenoh thread: copy and wake, nothing else.
        if len(self._queue) == self._queue.maxlen:
            self.overwritten += 1
        self._queue.append((str(sample.key_expr), sample.payload.to_bytes()))
        self.received += 1
        self._wake.set()

    def drain(self) -> list[tuple[str, T]]:
        out: list[tuple[str, T]] = []
        while self._queue:
            key, payload = self._queue.popleft()
            msg = self.codec.decode(payload, key)
            if msg is not None:
                out.append((key, msg))
        return out


class Publisher(Generic[T]):
    def __init__(self, node: Node, topic_: Topic, key: str) -> None:
        self.topic = topic_
        self.key = key
        self._pub = node.session.declare_publisher(key)
        self._source = node.service
        self.seq = 0
        self.sent = 0

    def header(self, valid: bool = True, stamp_ns: int | None = None) -> Header:
        h = Header(
            stamp_ns=stamp_ns if stamp_ns is not None else time.time_ns(),
            seq=self.seq,
            source=self._source,
            valid=valid,
        )
        self.seq += 1
        return h

    def put(self, message: T) -> None:
        self._pub.put(encode(message))
        self.sent += 1

    def undeclare(self) -> None:
        self._pub.undeclare()


class Node:
    """One service's connection to the system. Use as a context manager; `spin` runs the loop."""

    def __init__(self, service: str, settings: NodeSettings, install_signals: bool = True) -> None:
        self.service = service
        self.settings = settings
        self.vehicle = settings.vehicle
        self.stop = threading.Event()
        self.wake = threading.Event()
        self.freshness = Freshness()
        self.metrics: dict[str, float] = {}
        self.detail = ""
        self._inboxes: list[Inbox[Any]] = []
        self._subs: list[Any] = []
        self._pubs: list[Publisher[Any]] = []
        self._start = time.monotonic()
        self._install_signals = install_signals
        self._signalled = False
        self.session: zenoh.Session

    # --- lifecycle
    def __enter__(self) -> Node:
        if self._install_signals and threading.current_thread() is threading.main_thread():
            self._watch_signals()
        if self.settings.nice and hasattr(os, "nice"):
            # "At least this nice", not "this much nicer": services composed in one process (tests, a bench) must
            # not push each other's niceness up step by step.
            now = os.nice(0)
            if self.settings.nice > now:
                os.nice(self.settings.nice - now)
        self.session = open_session(self.settings.zenoh())
        self._token = self.session.liveliness().declare_token(liveliness_key(self.vehicle, self.service))
        self._status = self.publisher("status")
        log.info("%s up on vehicle %s", self.service, self.vehicle)
        return self

    def __exit__(self, et: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        try:
            self._publish_status("stopping")
        except Exception:  # the session may already be gone; exiting matters more than the last status
            log.debug("last status not sent", exc_info=True)
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs:
            pub.undeclare()
        self._token.undeclare()
        self.session.close()
        log.info("%s stopped", self.service)

    def _watch_signals(self) -> None:
        # Python runs a signal handler on the main thread, and only between two bytecodes: a main thread stuck in
        # a native call (a Zenoh put or close that never returns) would never see the stop, and a handler that
        # took a lock the interrupted code holds would wait forever. So the handler does nothing; the C-level
        # handler writes each signal's number to a pipe at once, whatever the main thread is doing, and a
        # watcher thread reads it and starts the stop.
        read_fd, write_fd = os.pipe()
        os.set_blocking(write_fd, False)  # set_wakeup_fd requires it; a full pipe drops a byte, never blocks
        for signum in (signal.SIGTERM, signal.SIGINT):
            signal.signal(signum, _ignore)
        signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        threading.Thread(target=self._watch, args=(read_fd,), name="signals", daemon=True).start()

    def _watch(self, read_fd: int) -> None:
        while True:
            for signum in os.read(read_fd, 64):
                if signum in (signal.SIGTERM, signal.SIGINT):
                    self._on_signal(signum)

    def _on_signal(self, signum: int) -> None:
        if self._signalled:  # a second signal: the operator means now
            log.warning("%s: second signal, leaving at once", self.service)
            logging.shutdown()
            os._exit(128 + signum)
        self._signalled = True
        self.stop.set()
        self.wake.set()
        # A stop must end the process even when a library call (the Zenoh teardown, say) never returns. First a
        # Python timer, which needs the GIL and leaves 0: a stop was asked for, and the loop has had its grace to
        # finish the step it was in. Then faulthandler's C thread, which needs no GIL (a call stuck holding it)
        # and leaves 1. Both write every thread's stack first, so the hang is seen, not just survived.
        faulthandler.dump_traceback_later(2 * STOP_GRACE_S, exit=True)
        timer = threading.Timer(STOP_GRACE_S, self._overdue)
        timer.daemon = True
        timer.start()

    def _overdue(self) -> None:
        log.error("%s still stopping %.1f s after the signal; stacks follow, then exit", self.service, STOP_GRACE_S)
        faulthandler.dump_traceback(all_threads=True)
        logging.shutdown()
        os._exit(0)

    # --- pub/sub
    def publisher(self, name: str, vehicle: str | None = None) -> Publisher[Any]:
        t = topic(name)
        pub: Publisher[Any] = Publisher(self, t, t.key(vehicle or self.vehicle, self.service))
        self._pubs.append(pub)
        return pub

    def subscribe(
        self, name: str, vehicle: str | None = None, max_age_s: float | None = None, newest_only: bool | None = None
    ) -> Inbox[Any]:
        """Subscribe to a registry topic; `vehicle="*"` takes every vehicle's (a ground detector)."""
        t = topic(name)
        newest = t.newest_only if newest_only is None else newest_only
        inbox: Inbox[Any] = Inbox(t, 1 if newest else FIFO_DEPTH, self.wake)
        self._subs.append(self.session.declare_subscriber(t.key(vehicle or self.vehicle), inbox.on_sample))
        self._inboxes.append(inbox)
        if max_age_s is not None:
            self.freshness.track(name, max_age_s)
        return inbox

    # --- loop
    def spin(
        self, step: Callable[[float], None], period_s: float | None = None, duration_s: float | None = None
    ) -> None:
        """Call `step(now)` whenever an input arrives, and at least every `period_s` when given."""
        next_status = time.monotonic()
        deadline = None if duration_s is None else time.monotonic() + duration_s
        next_tick = time.monotonic() if period_s else None
        while not self.stop.is_set():
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                break
            if now >= next_status:
                self._publish_status()
                next_status = now + self.settings.status_period_s
            waits = [next_status - now]
            if next_tick is not None:
                waits.append(next_tick - now)
            if deadline is not None:
                waits.append(deadline - now)
            if self.wake.wait(timeout=max(0.0, min(waits))):
                self.wake.clear()
            if self.stop.is_set():
                break
            now = time.monotonic()
            if next_tick is not None and period_s is not None and now >= next_tick:
                next_tick = max(next_tick + period_s, now)
            step(now)

    def counters(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for box in self._inboxes:
            n = box.topic.name
            out[f"{n}_received"] = box.received
            out[f"{n}_invalid"] = box.codec.invalid
            out[f"{n}_oversized"] = box.codec.oversized
            out[f"{n}_skipped"] = box.overwritten
        for pub in self._pubs:
            if pub.topic.name != "status":
                out[f"{pub.topic.name}_sent"] = pub.sent
        return out

    def _publish_status(self, state: str | None = None) -> None:
        now = time.monotonic()
        if state is None:
            state = "running" if self.freshness.all_fresh(now) else "degraded"
        self._status.put(
            ServiceStatus(
                header=self._status.header(),
                service=self.service,
                state=state,  # type: ignore[arg-type]
                uptime_s=now - self._start,
                inputs=self.freshness.report(now),
                counters=self.counters(),
                # encode() does not validate: a NaN metric would make every subscriber drop the whole status.
                metrics={k: max(-1e12, min(1e12, float(v))) for k, v in self.metrics.items() if math.isfinite(v)},
                detail=self.detail[:512],
            )
        )
