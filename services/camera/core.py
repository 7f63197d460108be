"""Frame sources and frame shaping, free of any transport.

A source is a video file, a folder of images or a camera device, all read through OpenCV. `CameraCore.update`
turns one captured image into the grayscale, resized pixels a Frame carries; the service loop owns the timing and
the publishing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".webp")
Image = npt.NDArray[np.uint8]


class SourceError(RuntimeError):
    """The frame source is missing or cannot be read."""


class Source:
    """One image per `read()`; None at the end of a finite source."""

    def read(self) -> Image | None:
        raise NotImplementedError

    def rewind(self) -> bool:
        """Start again from the first image; False when the source cannot (a live device)."""
        return False

    def close(self) -> None:
        return None


class FolderSource(Source):
    def __init__(self, folder: Path) -> None:
        self.paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise SourceError(f"camera source {str(folder)!r} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        self._next = 0

    def read(self) -> Image | None:
        if self._next >= len(self.paths):
            return None
        path = self.paths[self._next]
        self._next += 1
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise SourceError(f"cannot read image {str(path)!r}")
        return _as_uint8(image)

    def rewind(self) -> bool:
        self._next = 0
        return True


class CaptureSource(Source):
    """A video file or a camera device, through cv2.VideoCapture."""

    def __init__(self, target: str | int) -> None:
        self.target = target
        self._cap: Any = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            kind = "camera device" if isinstance(target, int) else "video file"
            raise SourceError(f"cannot open {kind} {target!r} as a camera source")
        self._frames_read = 0

    def read(self) -> Image | None:
        ok, image = self._cap.read()
        if not ok or image is None:
            if self._frames_read == 0:
                raise SourceError(f"camera source {self.target!r} opened but yields no frames")
            return None
        self._frames_read += 1
        return _as_uint8(image)

    def rewind(self) -> bool:
        if isinstance(self.target, int):
            return False
        return bool(self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0))

    def close(self) -> None:
        self._cap.release()


def open_source(spec: str) -> Source:
    """A digit string is a device index; otherwise a folder of images or a video file."""
    if not spec:
        raise SourceError("no camera source given: set --source to a video file, an image folder or a device index")
    if spec.isdigit():
        return CaptureSource(int(spec))
    path = Path(spec)
    if not path.exists():
        raise SourceError(f"camera source {spec!r} does not exist")
    if path.is_dir():
        return FolderSource(path)
    return CaptureSource(str(path))


def _as_uint8(image: npt.NDArray[Any]) -> Image:
    if image.dtype == np.uint8:
        return image.astype(np.uint8, copy=False)
    if image.dtype == np.uint16:  # 16-bit PNG/TIFF: keep the top byte
        return np.asarray(image >> 8, dtype=np.uint8)
    return np.asarray(np.clip(image, 0, 255), dtype=np.uint8)


def to_gray(image: Image) -> Image:
    if image.ndim == 2:
        return image
    if image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)


@dataclass(frozen=True)
class PinholeModel:
    fx: float
    fy: float
    cx: float
    cy: float


def intrinsics_from_fov(width: int, height: int, fov_deg: float) -> PinholeModel:
    """Square pixels, principal point at the image centre, horizontal field of view `fov_deg`."""
    f = (width / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    return PinholeModel(fx=f, fy=f, cx=width / 2.0, cy=height / 2.0)


class CameraCore:
    """Shapes captured images into mono8 pixels of a fixed size."""

    def __init__(self, width: int, height: int) -> None:
        self.width = width
        self.height = height

    def update(self, image: Image) -> bytes:
        gray = to_gray(image)
        if gray.shape != (self.height, self.width):
            # INTER_AREA when shrinking avoids aliasing; INTER_LINEAR when enlarging.
            shrink = gray.shape[0] > self.height or gray.shape[1] > self.width
            gray = np.asarray(
                cv2.resize(
                    gray, (self.width, self.height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
                ),
                dtype=np.uint8,
            )
        return np.ascontiguousarray(gray).tobytes()
