"""The camera's cheap path: JPEG bytes kept as they came, a grayscale decode, and the policy view by OpenCV.

A camera that delivers MJPEG needs no colour decode and no re-encode: its bytes go out on
``image/compressed`` untouched, and the policy view comes from the JPEG's luma alone (no chroma, no
colour conversion) area-resized by OpenCV. That view equals ``lira_hw.imaging.policy_view`` of the
full colour decode within a grey level (the luma of the decoded RGB is the JPEG's Y up to rounding),
at a fraction of the cost. Needs OpenCV (the ``hw`` extra).
"""

from __future__ import annotations

import cv2
import numpy as np

from lira_hw.errors import ProtocolError
from lira_hw.interfaces import Frame


def encode(image: np.ndarray, quality: int = 85) -> bytes:
    """JPEG bytes of an rgb8 or mono8 image."""
    bgr = image if image.ndim == 2 else image[..., ::-1]  # OpenCV wants BGR
    ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ProtocolError("JPEG encoding failed")
    return data.tobytes()


def is_jpeg(data: np.ndarray) -> bool:
    """True when a capture's buffer is an undecoded JPEG (a 1xN or Nx1 uint8 array starting FF D8)."""
    return (
        data.dtype == np.uint8
        and data.ndim <= 2
        and min(data.shape) == 1
        and data.size > 2
        and (data.flat[0] == 0xFF and data.flat[1] == 0xD8)
    )


def gray_frame(stamp: float, data: bytes, frame_id: str = "camera") -> Frame:
    """A ``Frame`` carrying ``data`` as its JPEG and the full-size luma decode as its mono8 image."""
    gray = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise ProtocolError(f"cannot decode a JPEG of {len(data)} bytes")
    return Frame(stamp, gray, frame_id, jpeg=data)


def policy_view(image: np.ndarray, size: int) -> np.ndarray:
    """``lira_hw.imaging.policy_view`` by OpenCV (grey, then ``INTER_AREA``): equal within a grey level."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA)
