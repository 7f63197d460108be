"""A stop signal ends a node's process: at once when the loop and teardown are well, and within the grace (with
every thread's stack in its output) when the teardown never returns or the loop is stuck in a native call that
never gives Python's signal handler a turn; a second signal leaves at once."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from conftest import ROOT, wait_until

# A node that says when it is spinning; "hang" makes its Zenoh teardown never return, as a stuck library call would;
# "native" blocks its loop in a C call that signals do not interrupt (locking a glibc default mutex it already holds,
# whose all-zero bytes are PTHREAD_MUTEX_INITIALIZER), so the main thread never runs Python again.
SCRIPT = textwrap.dedent(
    """
    import ctypes, sys, time
    import services.runtime.node as node_mod
    from services.runtime import Node, NodeSettings
    node_mod.STOP_GRACE_S = 1.0

    class StuckClose:
        def __init__(self, session):
            self.session = session
        def __getattr__(self, name):
            return getattr(self.session, name)
        def close(self):
            time.sleep(3600)

    with Node("probe", NodeSettings(connect=[sys.argv[1]])) as node:
        if sys.argv[2] == "hang":
            node.session = StuckClose(node.session)
        print("spinning", flush=True)
        if sys.argv[2] == "native":
            libc, mutex = ctypes.CDLL(None), ctypes.create_string_buffer(64)
            libc.pthread_mutex_lock(mutex)
            libc.pthread_mutex_lock(mutex)
        node.spin(lambda now: None, period_s=0.01)
        print("left the loop", flush=True)
    """
)


@contextmanager
def probe(router: str, mode: str, tmp_path: Path) -> Iterator[tuple[subprocess.Popen[bytes], Path]]:
    """The probe, spinning; killed on the way out whatever the test did."""
    log = tmp_path / "probe.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-c", SCRIPT, router, mode], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT
        )
    try:
        wait_until(lambda: "spinning" in log.read_text(), 60, "the probe to spin")
        yield proc, log
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


@pytest.mark.parametrize("mode", ["well", "hang", "native"])
def test_sigterm_ends_the_process(router: str, mode: str, tmp_path: Path) -> None:
    with probe(router, mode, tmp_path) as (proc, log):
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(60)
    out = log.read_text()
    assert code == 0, out
    assert ("left the loop" in out) == (mode != "native")
    if mode != "well":
        assert "still stopping" in out
        assert "most recent call first" in out  # faulthandler's stack of each thread
    else:
        assert "still stopping" not in out


def test_second_signal_leaves_at_once(router: str, tmp_path: Path) -> None:
    with probe(router, "hang", tmp_path) as (proc, log):
        proc.send_signal(signal.SIGTERM)
        wait_until(lambda: "left the loop" in log.read_text(), 30, "the loop to end")
        proc.send_signal(signal.SIGINT)
        code = proc.wait(60)
    assert code == 128 + signal.SIGINT, log.read_text()
