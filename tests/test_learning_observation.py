"""The policies' views: what a scan and a camera frame look like to the encoders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw import msgs
from lira_hw.imaging import policy_view
from lira_hw.interfaces import Frame, Scan
from lira_hw.learning.observation import camera_view, lidar_view

CONFIG = config_mod.defaults()
RANGE_MAX = CONFIG["observation"]["lidar_range_max"]


def full_scan(beams: int = 360, angle_min: float = -math.pi) -> tuple[Scan, np.ndarray]:
    ranges = np.full(beams, np.inf)
    return Scan(0.0, angle_min, 2 * math.pi / beams, ranges), ranges


def test_obstacle_on_the_left_appears_on_the_left_of_the_view():
    scan, ranges = full_scan()
    angles = scan.angles
    ranges[np.abs(angles - math.radians(30)) < math.radians(3)] = 1.5  # left (counter-clockwise)
    ranges[np.abs(angles - math.pi) < 0.3] = 0.5  # behind: outside the field of view
    view = lidar_view(scan, CONFIG)
    assert view.shape == (130,) and view.min() >= 0 and view.max() <= 1
    # Beam i covers [-65 + i, -64 + i] degrees: +30 deg is beam 95, right to left.
    assert view[95] == pytest.approx(1.5 / RANGE_MAX)
    assert np.all(view[:90] == 1.0) and np.all(view[100:] == 1.0)


def test_a_thin_pole_in_a_dense_scan_is_not_lost():
    scan, ranges = full_scan(beams=4000)
    ranges[2000] = 0.8  # one beam straight ahead (angle 0)
    view = lidar_view(scan, CONFIG)
    assert view.min() == pytest.approx(0.8 / RANGE_MAX) and np.sum(view < 1) == 1


def test_misses_and_far_ranges_read_as_the_maximum():
    scan, ranges = full_scan()
    ranges[:] = 7.0
    ranges[170:175] = np.nan
    ranges[180:185] = 0.0  # RPLiDAR reports no return as 0
    assert np.all(lidar_view(scan, CONFIG) == 1.0)


def test_a_sim_scan_of_exactly_the_view_passes_through_unchanged():
    ranges = np.linspace(0.2, 2.9, 130)
    scan = Scan(0.0, math.radians(-64.5), math.radians(1.0), ranges)
    np.testing.assert_allclose(lidar_view(scan, CONFIG), ranges / RANGE_MAX)


def test_a_coarse_scan_and_a_scan_from_0_to_2pi_are_resampled():
    ranges = np.full(90, 2.0)
    ranges[0] = 1.0  # straight ahead, angle 0
    scan = Scan(0.0, 0.0, 2 * math.pi / 90, ranges)  # 4 degree steps, starting ahead
    view = lidar_view(scan, CONFIG)
    assert view[64] == pytest.approx(1.0 / RANGE_MAX) and view[65] == pytest.approx(1.0 / RANGE_MAX)
    assert np.all(view[:60] == pytest.approx(2.0 / RANGE_MAX))
    narrow = Scan(0.0, math.radians(-20), math.radians(1.0), np.full(41, 1.0))
    view = lidar_view(narrow, CONFIG)
    assert np.all(view[45:85] < 1) and np.all(view[:40] == 1.0)  # unseen sides read as free


def test_camera_view_of_a_full_size_rgb_frame():
    image = np.full((480, 640, 3), 255, np.uint8)
    image[:, :320] = 0  # left half black
    view = camera_view(Frame(0.0, image), CONFIG)
    assert view.shape == (32, 32) and view.dtype == np.float64
    assert np.all(view[:, :16] == 0.0) and np.all(view[:, 16:] == 1.0)


def test_camera_view_is_the_same_from_a_full_frame_and_from_the_published_image():
    rng = np.random.default_rng(0)
    frame = Frame(0.0, rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
    published = msgs.image_to_frame(msgs.frame_to_image(Frame(0.0, policy_view(frame.image, 32))))
    np.testing.assert_array_equal(camera_view(frame, CONFIG), camera_view(published, CONFIG))


def test_camera_view_refuses_what_is_not_an_image():
    with pytest.raises(ValueError, match="uint8"):
        camera_view(Frame(0.0, np.zeros((32, 32), np.float32)), CONFIG)
    with pytest.raises(ValueError):
        camera_view(Frame(0.0, np.zeros((32, 32, 5), np.uint8)), CONFIG)
