"""Two nodes exchange a 640x640 frame through a real router process."""

from __future__ import annotations

import threading

from conftest import wait_until

from schemas import Frame
from services.runtime import Node, NodeSettings


def test_frame_crosses_router(router: str) -> None:
    s = NodeSettings(connect=[router])
    got: list[tuple[str, int, int]] = []
    with Node("pub", s, install_signals=False) as a, Node("sub", s, install_signals=False) as b:
        inbox = b.subscribe("frame_c1", max_age_s=1.0)
        pub = a.publisher("frame_c1")

        def step(now: float) -> None:
            for key, msg in inbox.drain():
                got.append((key, msg.header.seq, len(msg.data)))
                b.freshness.seen("frame_c1", now)

        t = threading.Thread(target=b.spin, args=(step,), kwargs={"period_s": 0.05, "duration_s": 10})
        t.start()

        def send_and_check() -> bool:
            pub.put(
                Frame(header=pub.header(), camera="c1", width=640, height=640, encoding="mono8", data=bytes(640 * 640))
            )
            return bool(got)

        wait_until(send_and_check, 10, "a frame to arrive")
        b.stop.set()
        t.join(5)
    assert got[0][0] == "uavugv/uav1/camera/c1"
    assert got[0][2] == 640 * 640
