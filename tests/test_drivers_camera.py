"""OpenCVCamera reading a video file written with cv2.VideoWriter."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from drivers.camera import OpenCVCamera
from lira_hw.config import defaults
from lira_hw.errors import DeviceError


def write_video(path, frames: int = 6, size=(96, 64), codec: str = "MJPG") -> list[np.ndarray]:
    """A short file whose frame k is a flat colour; returns the RGB colours written."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), 30.0, size)
    colours = []
    for k in range(frames):
        rgb = np.array([40 * k % 256, 200, 255 - 30 * k], np.uint8)
        writer.write(np.full((size[1], size[0], 3), rgb[::-1], np.uint8))  # the writer takes BGR
        colours.append(rgb)
    writer.release()
    return colours


def frame_indices(images: list[np.ndarray], colours: list[np.ndarray]) -> list[int]:
    """Which written frame each image is, by its mean colour."""
    index = []
    for image in images:
        mean = image.reshape(-1, 3).mean(axis=0)
        [k] = [k for k, c in enumerate(colours) if np.allclose(mean, c, atol=6)]
        index.append(k)
    return index


def assert_in_order_and_looping(index: list[int], frames: list) -> None:
    """Each frame is one of the file's (read returns the newest, so a slow reader may skip one)."""
    steps = np.diff(index) % (max(index) + 1)
    assert np.all(steps >= 1) and np.mean(steps == 1) > 0.5  # in order, and the file loops
    assert len(set(index)) >= 4
    assert all(b.stamp > a.stamp for a, b in itertools.pairwise(frames))


def test_an_mjpeg_source_gives_its_jpeg_untouched_and_the_grey_decode(tmp_path):
    path = tmp_path / "course.avi"
    colours = write_video(path)
    packets = []  # what the file holds, read independently
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_FORMAT, -1)
    while (packet := cap.read())[0]:
        packets.append(packet[1].tobytes())
    cap.release()
    config = defaults().with_overrides({"camera.source": str(path), "camera.rate": 30.0})
    with OpenCVCamera.from_config(config) as cam:
        frames = [cam.read(timeout=2.0) for _ in range(2 * len(colours))]
    assert all(f.jpeg in packets for f in frames)
    assert all(f.encoding == "mono8" and f.image.shape == (64, 96) for f in frames)
    decoded = [cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1] for f in frames]
    for f, rgb in zip(frames, decoded, strict=True):
        np.testing.assert_allclose(f.image, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), atol=1)
    assert_in_order_and_looping(frame_indices(decoded, colours), frames)


def test_a_decoded_source_reads_as_rgb_frames_of_the_configured_size(tmp_path):
    path = tmp_path / "course.avi"
    colours = write_video(path, codec="FFV1")
    config = defaults().with_overrides(
        {"camera.source": str(path), "camera.width": 48, "camera.height": 32, "camera.rate": 30.0}
    )
    with OpenCVCamera.from_config(config) as cam:
        frames = [cam.read(timeout=2.0) for _ in range(2 * len(colours))]
    assert all(f.image.shape == (32, 48, 3) and f.encoding == "rgb8" and f.jpeg is None for f in frames)
    assert_in_order_and_looping(frame_indices([f.image for f in frames], colours), frames)


def test_a_missing_source_is_a_clear_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open"):
        OpenCVCamera(str(tmp_path / "nope.avi"))
