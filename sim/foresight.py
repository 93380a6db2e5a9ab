"""Where the robot will be if it keeps its command, and how close that takes it to an obstacle.

What a person watching the robot judges at a glance: the body (a rectangle) swept along the arc of
the current command for a short horizon, against the obstacles of the world (boxes and cylinders)
and its walls. Pure geometry on the world's spec, so it needs no physics engine and does not move
the robot.
"""

from __future__ import annotations

import math

import numpy as np

from lira_hw.geometry import unicycle
from sim.physics import RobotSpec
from sim.world import WorldSpec

OUTLINE_STEP = 0.02  # [m] spacing of the points that stand for the body's outline


def _outline(robot: RobotSpec) -> np.ndarray:
    """Points on the body's rectangle (robot frame, x forward), every ``OUTLINE_STEP``."""
    hl, hw = robot.length / 2, robot.width / 2
    xs = np.linspace(-hl, hl, max(2, math.ceil(robot.length / OUTLINE_STEP) + 1))
    ys = np.linspace(-hw, hw, max(2, math.ceil(robot.width / OUTLINE_STEP) + 1))
    sides = [
        np.stack([xs, np.full_like(xs, hw)], 1),
        np.stack([xs, np.full_like(xs, -hw)], 1),
        np.stack([np.full_like(ys, hl), ys], 1),
        np.stack([np.full_like(ys, -hl), ys], 1),
    ]
    return np.concatenate(sides)


def _box_distance(points: np.ndarray, cx: float, cy: float, yaw: float, hl: float, hw: float) -> np.ndarray:
    """Signed distance of each point to a rotated rectangle (negative inside)."""
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = points[:, 0] - cx, points[:, 1] - cy
    q = np.abs(np.stack([c * dx + s * dy, -s * dx + c * dy], 1)) - (hl, hw)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    return outside + np.minimum(q.max(axis=1), 0.0)


class Foresight:
    """Predicted gaps between the robot's body and the obstacles and walls of ``spec``."""

    def __init__(self, spec: WorldSpec, robot: RobotSpec) -> None:
        self.spec, self.robot = spec, robot
        self._outline = _outline(robot)

    def gap(self, x: float, y: float, yaw: float) -> float:
        """Smallest gap between the body at this pose and any obstacle or wall [m] (negative: overlapping)."""
        reach = math.hypot(self.robot.length, self.robot.width) / 2
        near = [o for o in self.spec.solids if math.hypot(o.x - x, o.y - y) < o.radius + reach + 1.0]
        if not near:
            return math.inf
        c, s = math.cos(yaw), math.sin(yaw)
        body = self._outline @ np.array([[c, s], [-s, c]]) + (x, y)
        hl, hw = self.robot.length / 2, self.robot.width / 2
        gap = math.inf
        for o in near:
            if o.shape == "cylinder":
                d = np.hypot(body[:, 0] - o.x, body[:, 1] - o.y) - o.width / 2
            else:
                d = _box_distance(body, o.x, o.y, o.yaw, o.length / 2, o.width / 2)
                corners = np.array(
                    [
                        (
                            o.x + a * o.length / 2 * math.cos(o.yaw) - b * o.width / 2 * math.sin(o.yaw),
                            o.y + a * o.length / 2 * math.sin(o.yaw) + b * o.width / 2 * math.cos(o.yaw),
                        )
                        for a in (-1, 1)
                        for b in (-1, 1)
                    ]
                )
                d = np.concatenate([d, _box_distance(corners, x, y, yaw, hl, hw)])
            gap = min(gap, float(d.min()))
        return gap

    def predicted_gap(
        self, x: float, y: float, yaw: float, linear: float, angular: float, horizon: float, dt: float = 0.1
    ) -> float:
        """Smallest gap over the next ``horizon`` seconds if the robot keeps (linear, angular)."""
        gap = self.gap(x, y, yaw)
        for _ in range(max(1, math.ceil(horizon / dt))):
            x, y, yaw = unicycle(x, y, yaw, linear, angular, dt)
            gap = min(gap, self.gap(x, y, yaw))
        return gap
