"""Where the emulators take their data from: a small protocol, and a default synthetic room.

``RangeSource.ranges(angles)`` gives what a 2D lidar at the robot sees (angles counter-clockwise
from straight ahead, REP 103); ``BaseSource`` integrates commanded velocities into a pose and gives
the base's own sensors. The PyBullet world can implement the same two methods later.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from lira_hw.geometry import unicycle, wrap_angle


class RangeSource(Protocol):
    """What the lidar sees."""

    def ranges(self, angles: np.ndarray) -> np.ndarray:
        """Distance [m] along each beam (rad, CCW from ahead, lidar frame); inf where nothing is hit."""
        ...


class BaseSource(Protocol):
    """How the base moves and what its own sensors read."""

    def step(self, dt: float, linear: float, angular: float) -> None:
        """Advance the world by ``dt`` s with the base driving at (linear, angular)."""
        ...

    def velocity(self) -> tuple[float, float]:
        """The base's actual (linear [m/s], angular [rad/s])."""
        ...

    def sensor_ranges(self) -> dict[str, float]:
        """The four infrared ranges [m] by name: fl, fr, rl, rr."""
        ...

    def battery(self) -> float:
        """Battery voltage [V]."""
        ...


class SyntheticRoom:
    """A rectangular room with a round pillar; a unicycle robot in it. Implements both sources."""

    def __init__(
        self,
        width: float = 5.0,
        depth: float = 4.0,
        pillar: tuple[float, float, float] = (1.2, 0.6, 0.35),
        pose: tuple[float, float, float] = (-0.5, -0.3, 0.4),
        range_max: float = 12.0,
    ) -> None:
        self.half = (width / 2, depth / 2)
        self.pillar = pillar
        self.x, self.y, self.yaw = pose
        self.range_max = range_max
        self._v = (0.0, 0.0)
        self.voltage = 12.4

    def ray(self, x: float, y: float, angles: np.ndarray) -> np.ndarray:
        """Distance from (x, y) along world angles to the first wall or the pillar."""
        dx, dy = np.cos(angles), np.sin(angles)
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (self.half[0] - x) / dx, (-self.half[0] - x) / dx)
            ty = np.where(dy > 0, (self.half[1] - y) / dy, (-self.half[1] - y) / dy)
        t = np.fmin(np.where(np.isfinite(tx) & (tx >= 0), tx, np.inf), np.where(ty >= 0, ty, np.inf))
        cx, cy, r = self.pillar
        ox, oy = x - cx, y - cy
        b = ox * dx + oy * dy
        disc = b * b - (ox * ox + oy * oy - r * r)
        hit = disc >= 0
        tc = -b - np.sqrt(np.where(hit, disc, 0.0))
        t = np.where(hit & (tc > 0), np.minimum(t, tc), t)
        return np.where(t <= self.range_max, t, np.inf)

    def ranges(self, angles: np.ndarray) -> np.ndarray:
        """What a lidar at the robot's centre sees."""
        return self.ray(self.x, self.y, self.yaw + np.asarray(angles, dtype=float))

    def step(self, dt: float, linear: float, angular: float) -> None:
        """Unicycle motion, stopped by the walls."""
        x, y, yaw = unicycle(self.x, self.y, self.yaw, linear, angular, dt)
        margin = 0.15
        if abs(x) < self.half[0] - margin and abs(y) < self.half[1] - margin:
            self.x, self.y = x, y
        self.yaw = wrap_angle(yaw)
        self._v = (linear, angular)
        self.voltage = max(10.5, self.voltage - 1e-5 * dt)

    def velocity(self) -> tuple[float, float]:
        """The commanded velocity (no slip)."""
        return self._v

    def sensor_ranges(self) -> dict[str, float]:
        """Front sensors look ahead, rear ones behind, 5 cm either side of the centre line."""
        out = {}
        for name, side, back in (("fl", 1, 0), ("fr", -1, 0), ("rl", 1, 1), ("rr", -1, 1)):
            ox = 0.1 * (-1 if back else 1)
            sx = self.x + ox * math.cos(self.yaw) - 0.05 * side * math.sin(self.yaw)
            sy = self.y + ox * math.sin(self.yaw) + 0.05 * side * math.cos(self.yaw)
            d = float(self.ray(sx, sy, np.array([self.yaw + math.pi * back]))[0])
            out[name] = min(d, 8.19)
        return out

    def battery(self) -> float:
        """A slowly draining 3S pack."""
        return self.voltage
