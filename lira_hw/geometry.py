"""Planar geometry shared by the drivers, the simulator and the mocks: angle wrap, pose integration, yaw.

One copy of each, so the mock base, the firmware emulator and the PyBullet world move a body the
same way (REP 103: x forward, y left, yaw counter-clockwise).
"""

from __future__ import annotations

import math


def wrap_angle(angle: float) -> float:
    """``angle`` [rad] wrapped into [-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def unicycle(x: float, y: float, yaw: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """The exact pose after ``v`` [m/s], ``w`` [rad/s] for ``dt`` s (an arc, or a straight when w = 0).

    The yaw is not wrapped, so a caller integrating many steps keeps a continuous heading.
    """
    if abs(w) < 1e-9:
        return x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw), yaw
    yaw2 = yaw + w * dt
    r = v / w
    return x + r * (math.sin(yaw2) - math.sin(yaw)), y - r * (math.cos(yaw2) - math.cos(yaw)), yaw2


def yaw_of_quaternion(x: float, y: float, z: float, w: float) -> float:
    """The yaw [rad] of a quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quaternion_of_yaw(yaw: float, pitch: float = 0.0) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a rotation by ``yaw`` [rad] about z after ``pitch`` about y
    (a positive pitch looks down: a camera's tilt)."""
    cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return -sy * sp, cy * sp, sy * cp, cy * cp
