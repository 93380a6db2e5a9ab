"""A generated MJPEG video standing in for a USB camera: OpenCV reads it as the camera's raw JPEG packets.

The narrowest seam for the camera: ``OpenCVCamera`` opens the file through the same ``VideoCapture``
as a V4L2 device and gets the same undecoded JPEG buffers, so the bench and the tests run the real
driver's path.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from lira_hw.mock import synthetic_frames


def write_mjpeg(
    path: str | Path, width: int = 640, height: int = 480, rate: float = 30.0, frames: int = 60
) -> Path:
    """Write ``frames`` of a textured panning scene as an MJPEG AVI at ``rate`` Hz; returns the path."""
    path = Path(path)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), rate, (width, height))
    if not writer.isOpened():
        raise OSError(f"cannot write an MJPEG video to {path}")
    try:
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 85)
        for rgb in synthetic_frames(width, height, frames):
            writer.write(rgb[..., ::-1])  # the writer takes BGR
    finally:
        writer.release()
    return path
