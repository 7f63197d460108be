"""Frame payload decoding shared by every service that looks at pixels."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from schemas.messages import Frame


def decode_gray(frame: Frame) -> NDArray[np.uint8] | None:
    """mono8 or JPEG payload -> (H, W) uint8, or None when it does not decode to the declared size."""
    if frame.encoding == "mono8":
        if len(frame.data) != frame.width * frame.height:
            return None
        return np.frombuffer(frame.data, np.uint8).reshape(frame.height, frame.width)
    img = cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if img is None or img.shape != (frame.height, frame.width):
        return None
    return np.asarray(img, dtype=np.uint8)
