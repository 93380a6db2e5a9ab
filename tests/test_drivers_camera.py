"""OpenCVCamera reading a video file written with cv2.VideoWriter."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest

from drivers.camera import OpenCVCamera
from lira_hw.config import defaults
from lira_hw.errors import DeviceError


def write_video(path, frames: int = 6, size=(96, 64)) -> list[np.ndarray]:
    """A short MJPG file whose frame k is a flat colour; returns the RGB colours written."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    colours = []
    for k in range(frames):
        rgb = np.array([40 * k % 256, 200, 255 - 30 * k], np.uint8)
        writer.write(np.full((size[1], size[0], 3), rgb[::-1], np.uint8))  # the writer takes BGR
        colours.append(rgb)
    writer.release()
    return colours


def test_reads_a_video_file_as_rgb_frames_of_the_configured_size(tmp_path):
    path = tmp_path / "course.avi"
    colours = write_video(path)
    config = defaults().with_overrides(
        {"camera.source": str(path), "camera.width": 48, "camera.height": 32, "camera.rate": 30.0}
    )
    with OpenCVCamera.from_config(config) as cam:
        frames = [cam.read(timeout=2.0) for _ in range(2 * len(colours))]
    assert all(f.image.shape == (32, 48, 3) and f.encoding == "rgb8" for f in frames)
    # each frame is one of the file's (read returns the newest, so a slow reader may skip one)
    index = []
    for f in frames:
        mean = f.image.reshape(-1, 3).mean(axis=0)
        [k] = [k for k, c in enumerate(colours) if np.allclose(mean, c, atol=6)]
        index.append(k)
    steps = np.diff(index) % len(colours)
    assert np.all(steps >= 1) and np.mean(steps == 1) > 0.5  # in order, and the file loops
    assert len(set(index)) >= 4
    assert all(b.stamp > a.stamp for a, b in itertools.pairwise(frames))


def test_a_missing_source_is_a_clear_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot open"):
        OpenCVCamera(str(tmp_path / "nope.avi"))
