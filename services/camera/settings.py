"""Camera settings: where frames come from, how fast, and how they are shaped."""

from __future__ import annotations

from typing import Annotated, Literal

from msgspec import Meta

from services.runtime import NodeSettings


class CameraSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    # A video file, a folder of images (read in sorted order) or a camera device index such as "0".
    source: str = ""
    camera: Literal["c1", "c2"] = "c1"
    rate_hz: Annotated[float, Meta(gt=0.0, le=1000.0)] = 30.0
    width: Annotated[int, Meta(ge=1, le=8192)] = 640
    height: Annotated[int, Meta(ge=1, le=8192)] = 640
    max_frames: Annotated[int, Meta(ge=0)] = 0  # 0: no limit
    loop: bool = False  # restart a file or folder at its end instead of exiting
    # Horizontal field of view; when set, every Frame carries pinhole intrinsics derived from it.
    fov_deg: Annotated[float, Meta(gt=0.0, lt=180.0)] | None = None
    pitch_deg: Annotated[float, Meta(ge=-90.0, le=90.0)] = 0.0
    mount_height_m: Annotated[float, Meta(ge=0.0, le=1e4)] = 0.0
