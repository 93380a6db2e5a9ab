"""The PyBullet world as the wire-level emulators' data source, so the real drivers meet a simulated robot.

``WorldSource`` implements ``drivers.emulators.sources.RangeSource`` (what a 360-degree RPLiDAR at the
robot sees) and ``BaseSource`` (the base moving under commanded velocities, its four infrared
rangers and battery). The emulators call it from their own threads; a lock keeps PyBullet to one.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from lira_hw.interfaces import Twist
from sim.physics import SimWorld

IR_RANGE = (0.01, 0.9)  # [m] the ROSbot's infrared rangers
IR_HEIGHT = 0.1  # [m]


class WorldSource:
    """A ``SimWorld`` behind the emulators' ``RangeSource`` and ``BaseSource`` protocols."""

    def __init__(self, world: SimWorld, battery: float = 12.4) -> None:
        self.world = world
        self.voltage = battery
        self._lock = threading.Lock()
        self._pending = 0.0  # [s] commanded time not yet stepped (steps come in whole substeps)

    def ranges(self, angles: np.ndarray) -> np.ndarray:
        """Distance [m] along each beam (rad, CCW from ahead); inf where nothing is hit in range."""
        with self._lock:
            x, y, yaw = self.world.pose
            lidar = self.world.lidar
            return self.world.cast(
                x, y, lidar.height, yaw + np.asarray(angles), lidar.range_min, lidar.range_max
            )

    def step(self, dt: float, linear: float, angular: float) -> None:
        """Drive at (linear, angular) for ``dt`` s of sim time, in the world's substeps."""
        with self._lock:
            self.world.command = Twist(float(linear), float(angular))
            sub = self.world.period / self.world.substeps
            self._pending += dt
            n = int(self._pending / sub + 1e-9)
            if n:
                self._pending -= n * sub
                self.world.step(n)

    def velocity(self) -> tuple[float, float]:
        """The velocity the wheels execute (the command, within the body's limits)."""
        r, cmd = self.world.robot, self.world.command
        return (
            min(max(cmd.linear, -r.max_linear), r.max_linear),
            min(max(cmd.angular, -r.max_angular), r.max_angular),
        )

    def sensor_ranges(self) -> dict[str, float]:
        """The four infrared ranges [m]: front ones look ahead, rear ones behind, from the corners."""
        with self._lock:
            x, y, yaw = self.world.pose
            half_l, half_w = self.world.robot.length / 2, self.world.robot.width / 2 - 0.03
            out = {}
            for name, side, back in (("fl", 1, 0), ("fr", -1, 0), ("rl", 1, 1), ("rr", -1, 1)):
                ox = -half_l if back else half_l
                sx = x + ox * math.cos(yaw) - half_w * side * math.sin(yaw)
                sy = y + ox * math.sin(yaw) + half_w * side * math.cos(yaw)
                d = self.world.cast(sx, sy, IR_HEIGHT, np.array([yaw + math.pi * back]), *IR_RANGE)[0]
                out[name] = float(min(d, IR_RANGE[1]))
            return out

    def battery(self) -> float:
        """Battery voltage [V] (constant in the simulation)."""
        return self.voltage
