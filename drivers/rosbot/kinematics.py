"""Skid-steer kinematics of the ROSbot 2 / 2R / 2 PRO: cmd_vel to four wheel speeds, wheel angles to odometry.

The geometry is Husarion's, from the ROS 2 driver that runs beside this firmware: husarion/rosbot_ros
(humble) ``rosbot_controller/config/diff_drive_controller.yaml`` @ 0aa626a11591d164a401ad1a9c05beed8b6cc0e5
gives ``wheel_radius: 0.0425``, ``wheel_separation: 0.186`` and ``wheel_separation_multiplier: 1.45``
("for skid drive kinematics it will act as ICR coefficient"), which diff_drive_controller multiplies
into an effective track of 0.2697 m. The firmware itself (rosbot_ros2_firmware ``include/wheels.hpp``)
turns each rad/s back into m/s with the same 0.0425 m radius. Later releases of that file (jazzy,
``config/rosbot/diff_drive_controller.yaml`` @ 04ee575fe4102106fca07e142249ffa0bb877ed5) use a
multiplier of 1.36 and wheel radius multipliers of 0.95: set ``base.track`` / ``base.wheel_radius``
to calibrate a robot on its own floor.

Wheel order is the firmware's: ``[RR, RL, FR, FL]`` on ``/_motors_cmd`` and ``/_motors_response``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lira_hw.geometry import unicycle, wrap_angle

WHEEL_RADIUS = 0.0425  # [m]
WHEEL_SEPARATION = 0.186  # [m]
SEPARATION_MULTIPLIER = 1.45
TRACK = WHEEL_SEPARATION * SEPARATION_MULTIPLIER  # [m] effective track of the skid-steer model
WHEELS = ("rr", "rl", "fr", "fl")  # index order of the firmware's arrays
RIGHT, LEFT = (0, 2), (1, 3)  # indices of the right and the left wheels


@dataclass(frozen=True)
class SkidSteer:
    """A four-wheel skid-steer base as a differential drive with an effective track."""

    wheel_radius: float = WHEEL_RADIUS
    track: float = TRACK

    def wheel_speeds(self, linear: float, angular: float) -> tuple[float, float, float, float]:
        """Wheel angular velocities [rad/s] in the firmware's order [RR, RL, FR, FL]."""
        right = (linear + angular * self.track / 2) / self.wheel_radius
        left = (linear - angular * self.track / 2) / self.wheel_radius
        return right, left, right, left

    def body_twist(self, wheels: tuple[float, ...] | list[float]) -> tuple[float, float]:
        """(linear [m], angular [rad]) of wheel values in [RR, RL, FR, FL] order (speeds or angle steps)."""
        right = (wheels[RIGHT[0]] + wheels[RIGHT[1]]) / 2 * self.wheel_radius
        left = (wheels[LEFT[0]] + wheels[LEFT[1]]) / 2 * self.wheel_radius
        return (right + left) / 2, (right - left) / self.track


class WheelOdometry:
    """A pose (REP 105 ``odom`` frame) integrated from wheel angles, optionally turning with a gyro.

    ``update`` takes each joint-state sample; a jump backwards in time or a first sample only sets the
    reference (a firmware reboot resets its encoders to zero, the pose carries on).
    """

    def __init__(self, kinematics: SkidSteer | None = None) -> None:
        self.kinematics = kinematics or SkidSteer()
        self.x = self.y = self.yaw = 0.0
        self.linear = self.angular = 0.0
        self.distance = 0.0  # [m] travelled, for checks and logs
        self._last: tuple[float, list[float]] | None = None

    def forget(self) -> None:
        """Drop the wheel reference (the next sample starts a new one; the pose is kept)."""
        self._last = None

    def update(self, stamp: float, positions: list[float], yaw_step: float | None = None) -> None:
        """Integrate to wheel ``positions`` [rad] at ``stamp`` [s]; ``yaw_step`` [rad] from a gyro turns."""
        if len(positions) != 4 or not all(math.isfinite(p) for p in positions):
            return
        last, self._last = self._last, (stamp, list(positions))
        if last is None or stamp <= last[0]:
            return
        dt = stamp - last[0]
        ds, dyaw = self.kinematics.body_twist([p - q for p, q in zip(positions, last[1], strict=True)])
        if yaw_step is not None and math.isfinite(yaw_step):
            dyaw = yaw_step
        self.x, self.y, yaw = unicycle(self.x, self.y, self.yaw, ds, dyaw, 1.0)
        self.yaw = wrap_angle(yaw)
        self.linear, self.angular = ds / dt, dyaw / dt
        self.distance += abs(ds)
