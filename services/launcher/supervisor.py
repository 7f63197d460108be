"""Runs child processes, restarts the ones that crash with exponential back-off, and stops them all in order.

Exit status decides what happens to a child that ends on its own: 0 means it finished its work (a camera at
the end of its video) and it is left alone; 2 means it refused its settings, which a restart cannot fix; anything
else, a signal included, is a crash and is restarted after a back-off that doubles up to a cap and resets once
the child has stayed up for a while.
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger("launcher")
EXIT_BAD_SETTINGS = 2
PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM if the launcher itself dies, so nothing is left behind."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    name: str
    argv: list[str]
    group: int = 1  # stop order: higher groups stop first (services before the router)
    proc: subprocess.Popen[bytes] | None = None
    started_s: float = 0.0
    restart_at_s: float | None = None
    backoff_s: float = 0.0
    restarts: int = 0
    final: str | None = None  # why it is no longer run: "finished", "bad settings"
    pids: list[int] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid


class Supervisor:
    def __init__(
        self,
        cwd: Path,
        backoff_min_s: float = 0.5,
        backoff_max_s: float = 10.0,
        stable_s: float = 10.0,
        grace_s: float = 3.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cwd = cwd
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self.stable_s = stable_s
        self.grace_s = grace_s
        self.clock = clock
        self.children: list[Child] = []

    def add(self, name: str, argv: list[str], group: int = 1) -> Child:
        child = Child(name=name, argv=argv, group=group)
        self.children.append(child)
        return child

    def start(self, child: Child) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        child.proc = subprocess.Popen(
            child.argv,
            cwd=self.cwd,
            env=env,
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,
        )
        child.started_s = self.clock()
        child.restart_at_s = None
        child.pids.append(child.proc.pid)
        log.info(
            "started %s (pid %d)%s", child.name, child.proc.pid, f", restart {child.restarts}" if child.restarts else ""
        )

    def poll(self) -> None:
        """One supervision pass: notice exits, schedule and perform restarts. Never blocks."""
        now = self.clock()
        for child in self.children:
            if child.final is not None:
                continue
            if child.proc is not None:
                code = child.proc.poll()
                if code is None:
                    continue
                self._on_exit(child, code, now)
            if child.restart_at_s is not None and now >= child.restart_at_s:
                child.restarts += 1
                self.start(child)

    def _on_exit(self, child: Child, code: int, now: float) -> None:
        ran_s = now - child.started_s
        child.proc = None
        if code == 0:
            child.final = "finished"
            log.info("%s finished (exit 0) after %.1f s; not restarted", child.name, ran_s)
            return
        if code == EXIT_BAD_SETTINGS:
            child.final = "bad settings"
            log.error("%s refused its settings (exit 2); not restarted: fix its arguments", child.name)
            return
        how = f"signal {signal.Signals(-code).name}" if code < 0 else f"exit {code}"
        if ran_s >= self.stable_s or child.backoff_s == 0.0:
            child.backoff_s = self.backoff_min_s
        else:
            child.backoff_s = min(child.backoff_s * 2.0, self.backoff_max_s)
        child.restart_at_s = now + child.backoff_s
        log.warning("%s crashed (%s) after %.1f s; restarting in %.1f s", child.name, how, ran_s, child.backoff_s)

    def running(self) -> list[Child]:
        return [c for c in self.children if c.proc is not None and c.proc.poll() is None]

    def stop(self) -> None:
        """SIGTERM each group (highest first), wait up to the grace period, SIGKILL what is left."""
        for child in self.children:
            child.restart_at_s = None
        for group in sorted({c.group for c in self.children}, reverse=True):
            members = [c for c in self.children if c.group == group and c.proc is not None]
            for c in members:
                if c.proc is not None and c.proc.poll() is None:
                    c.proc.send_signal(signal.SIGTERM)
            deadline = self.clock() + self.grace_s
            for c in members:
                assert c.proc is not None
                try:
                    c.proc.wait(max(0.0, deadline - self.clock()))
                except subprocess.TimeoutExpired:
                    log.warning("%s did not stop within %.1f s of SIGTERM; killing it", c.name, self.grace_s)
                    c.proc.kill()
                    c.proc.wait()
                if c.proc.returncode not in (0, -signal.SIGTERM):
                    log.warning("%s exited %d on stop", c.name, c.proc.returncode)
                c.proc = None
