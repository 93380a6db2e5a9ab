"""The camera's cheap path gives the policy the view the learning code builds from logged frames.

On real JPEG bytes (a photograph, and the packets of a generated MJPEG video): the grey decode and
OpenCV's area resize against ``camera_view`` of the full colour decode that ``relearn`` would make
from the logged ``image/compressed``, within one grey level.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import matplotlib.cbook
import numpy as np
import pytest

from drivers.emulators.camera_video import write_mjpeg
from lira_hw import jpeg, msgs
from lira_hw.config import defaults
from lira_hw.errors import ProtocolError
from lira_hw.learning.observation import camera_view


def logged_view(data: bytes, size: int) -> np.ndarray:
    """What the learning code sees of a logged ``image/compressed``: its colour decode, viewed."""
    config = defaults().with_overrides({"observation.image_size": size})
    msg = msgs.decode(
        msgs.encode(msgs.frame_to_compressed(jpeg.gray_frame(0.0, data))), "sensor_msgs/msg/CompressedImage"
    )
    return np.rint(camera_view(msgs.compressed_to_frame(msg), config) * 255).astype(int)


def driver_view(data: bytes, size: int) -> np.ndarray:
    """What the driver node publishes on ``image`` for the camera's JPEG ``data``."""
    return jpeg.policy_view(jpeg.gray_frame(0.0, data).image, size).astype(int)


def video_packets(path, count: int) -> list[bytes]:
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_FORMAT, -1)
    packets = [cap.read()[1].tobytes() for _ in range(count)]
    cap.release()
    return packets


@pytest.mark.parametrize("size", [32, 24, 50])
def test_a_photographs_view_is_the_logged_view_within_a_grey_level(size) -> None:
    data = Path(matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)).read_bytes()
    view, reference = driver_view(data, size), logged_view(data, size)
    assert view.shape == (size, size) and reference.std() > 20  # a real picture, not a flat one
    assert np.abs(view - reference).max() <= 1


def test_a_cameras_mjpeg_views_are_the_logged_views_within_a_grey_level(tmp_path) -> None:
    for data in video_packets(write_mjpeg(tmp_path / "camera.avi", frames=4), 4):
        assert len(data) > 20_000  # as detailed as a USB camera's frame
        assert np.abs(driver_view(data, 32) - logged_view(data, 32)).max() <= 1


def test_the_jpeg_passes_through_the_message_untouched() -> None:
    data = jpeg.encode(np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8))
    msg = msgs.decode(
        msgs.encode(msgs.frame_to_compressed(jpeg.gray_frame(1.0, data))), "sensor_msgs/msg/CompressedImage"
    )
    assert bytes(msg.data) == data and msg.format == "jpeg"


def test_garbage_is_not_a_jpeg() -> None:
    assert not jpeg.is_jpeg(np.zeros((1, 100), np.uint8))
    assert not jpeg.is_jpeg(np.zeros((48, 64, 3), np.uint8))
    assert jpeg.is_jpeg(np.frombuffer(jpeg.encode(np.zeros((8, 8), np.uint8)), np.uint8)[None, :])
    with pytest.raises(ProtocolError, match="cannot decode"):
        jpeg.gray_frame(0.0, b"\xff\xd8garbage")
