"""Each Node holds a liveliness token: a liveliness subscriber with history sees it appear and disappear."""

from __future__ import annotations

import zenoh
from conftest import free_port, wait_until

from schemas import liveliness_key
from services.runtime import Node, NodeSettings, ZenohOptions, open_session


def test_liveliness_token_appears_and_disappears() -> None:
    port = free_port()
    opts = ZenohOptions(mode="peer", listen=(f"tcp/127.0.0.1:{port}",), connect=())
    key = liveliness_key("ugv3", "heading")
    assert key == "uavugv/ugv3/heading/alive"
    early: list[tuple[zenoh.SampleKind, str]] = []
    late: list[tuple[zenoh.SampleKind, str]] = []
    with open_session(opts) as observer:
        early_sub = observer.liveliness().declare_subscriber(
            "uavugv/*/*/alive", lambda s: early.append((s.kind, str(s.key_expr))), history=True
        )
        settings = NodeSettings(vehicle="ugv3", mode="peer", connect=[f"tcp/127.0.0.1:{port}"])
        with Node("heading", settings, install_signals=False):
            wait_until(lambda: (zenoh.SampleKind.PUT, key) in early, 10, "the token to appear")
            # A subscriber declared after the token still learns of it: that is what history is for.
            late_sub = observer.liveliness().declare_subscriber(
                "uavugv/*/*/alive", lambda s: late.append((s.kind, str(s.key_expr))), history=True
            )
            wait_until(lambda: (zenoh.SampleKind.PUT, key) in late, 10, "history to deliver the token")
            reply = list(observer.liveliness().get("uavugv/ugv3/*/alive", timeout=5.0))
            assert [str(r.ok.key_expr) for r in reply if r.ok is not None] == [key]
        wait_until(lambda: (zenoh.SampleKind.DELETE, key) in early, 10, "the token to disappear")
        wait_until(lambda: (zenoh.SampleKind.DELETE, key) in late, 10, "the token to disappear (late)")
        assert early.index((zenoh.SampleKind.PUT, key)) < early.index((zenoh.SampleKind.DELETE, key))
        early_sub.undeclare()
        late_sub.undeclare()
