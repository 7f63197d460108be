"""Camera service: publishes grayscale Frames from a video file, an image folder or a camera device."""

from __future__ import annotations

import logging
import time

from schemas import Frame, Intrinsics
from services.camera.core import CameraCore, Image, Source, SourceError, intrinsics_from_fov, open_source
from services.camera.settings import CameraSettings
from services.runtime import Node, load_settings

log = logging.getLogger("camera")


class _Loop:
    """Paces capture at `rate_hz` inside the node's loop, which also wakes for its status messages."""

    def __init__(self, node: Node, source: Source, first: Image, settings: CameraSettings) -> None:
        self.node = node
        self.source = source
        self.pending: Image | None = first
        self.s = settings
        self.core = CameraCore(settings.width, settings.height)
        self.pub = node.publisher(f"frame_{settings.camera}")
        self.period_s = 1.0 / settings.rate_hz
        self.next_due = time.monotonic()
        self.sent = 0
        self.started_s = time.monotonic()
        self.error: str | None = None
        self.intrinsics: Intrinsics | None = None
        if settings.fov_deg is not None:
            k = intrinsics_from_fov(settings.width, settings.height, settings.fov_deg)
            self.intrinsics = Intrinsics(
                fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, pitch_deg=settings.pitch_deg, height_m=settings.mount_height_m
            )

    def step(self, now: float) -> None:
        if now < self.next_due:
            return
        self.next_due = max(self.next_due + self.period_s, now)
        try:
            image = self._capture()
        except SourceError as exc:
            self.error = str(exc)
            log.error("%s", exc)
            self.node.stop.set()
            return
        if image is None:
            log.info("end of source after %d frames", self.sent)
            self.node.stop.set()
            return
        stamp_ns = time.time_ns()
        data = self.core.update(image)
        self.pub.put(
            Frame(
                header=self.pub.header(stamp_ns=stamp_ns),
                camera=self.s.camera,
                width=self.s.width,
                height=self.s.height,
                encoding="mono8",
                data=data,
                intrinsics=self.intrinsics,
            )
        )
        self.sent += 1
        elapsed = now - self.started_s
        if elapsed > 0:
            self.node.metrics["fps"] = self.sent / elapsed
        if self.s.max_frames and self.sent >= self.s.max_frames:
            log.info("published %d frames (--max-frames)", self.sent)
            self.node.stop.set()

    def _capture(self) -> Image | None:
        if self.pending is not None:
            image, self.pending = self.pending, None
            return image
        image = self.source.read()
        if image is None and self.s.loop and self.source.rewind():
            image = self.source.read()
        return image


def main(argv: list[str] | None = None) -> int:
    settings = load_settings(CameraSettings, "camera", argv, description=__doc__)
    try:
        source = open_source(settings.source)
        first = source.read()
        if first is None:
            raise SourceError(f"camera source {settings.source!r} yields no frames")
    except SourceError as exc:
        log.error("%s", exc)
        return 2
    try:
        with Node("camera", settings) as node:
            loop = _Loop(node, source, first, settings)
            node.detail = f"source {settings.source}"
            node.spin(loop.step, period_s=loop.period_s)
    finally:
        source.close()
    return 1 if loop.error else 0
