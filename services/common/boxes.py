"""Box facts shared by the heading service and the closed loop's truth inputs."""

from __future__ import annotations

from collections.abc import Sequence

EDGE_PX = 2.0  # a box within this of an image border is at the edge


def at_edge(xyxy: Sequence[float], width: float, height: float) -> bool:
    """The box (x1, y1, x2, y2 in pixels) touches a border of a width × height image."""
    x1, y1, x2, y2 = xyxy[:4]
    return bool(min(x1, y1, width - x2, height - y2) <= EDGE_PX)
