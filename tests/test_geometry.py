"""The shared planar geometry: angle wrap, the exact unicycle step, yaw <-> quaternion."""

from __future__ import annotations

import math

import pytest

from lira_hw.geometry import quaternion_of_yaw, unicycle, wrap_angle, yaw_of_quaternion


@pytest.mark.parametrize(
    ("angle", "wrapped"), [(0.0, 0.0), (3 * math.pi / 2, -math.pi / 2), (-7.0, -7.0 + 2 * math.pi)]
)
def test_wrap_angle_stays_in_minus_pi_to_pi(angle: float, wrapped: float) -> None:
    assert wrap_angle(angle) == pytest.approx(wrapped)


def test_unicycle_drives_a_full_circle_back_to_the_start() -> None:
    pose = (1.0, 2.0, 0.3)
    for _ in range(100):  # 100 steps of 2 pi / 100 at 0.5 rad/s: one turn
        pose = unicycle(*pose, 0.2, 0.5, 2 * math.pi / 0.5 / 100)
    assert pose[:2] == pytest.approx((1.0, 2.0), abs=1e-9)
    assert wrap_angle(pose[2]) == pytest.approx(0.3)


def test_unicycle_straight_and_arc_agree_as_the_turn_rate_vanishes() -> None:
    straight = unicycle(0.0, 0.0, 0.5, 0.2, 0.0, 1.0)
    assert straight == pytest.approx((0.2 * math.cos(0.5), 0.2 * math.sin(0.5), 0.5))
    assert unicycle(0.0, 0.0, 0.5, 0.2, 1e-4, 1.0) == pytest.approx(straight, abs=1e-4)


@pytest.mark.parametrize("yaw", [-3.0, -0.5, 0.0, 1.2, 3.1])
def test_yaw_survives_a_quaternion_round_trip(yaw: float) -> None:
    assert yaw_of_quaternion(*quaternion_of_yaw(yaw)) == pytest.approx(yaw)
