"""The path a careful driver takes through a world, and the command that follows it.

``Planner`` plans, once per world, a lateral offset from the centre line along the progress: zero on
the open line, a smooth swerve to pass each obstacle at a safe gap and back. ``desired_action(truth)``
follows that path by pure pursuit; it depends on the ground truth alone, so the scripted user
(``sim.gamepad``) and the experts' demonstrators call the same code.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lira_hw.config import Config, default
from lira_hw.geometry import wrap_angle
from lira_hw.interfaces import Twist
from sim.physics import GroundTruth, RobotSpec
from sim.world import Obstacle, WorldSpec

DS = 0.05  # [m] resolution of the planned offset profile
OTHER_SIDE = 0.1  # [m] the robot has taken an obstacle's other side once that far over its middle
# [rad] an aim point this far round is behind the robot: a turn on the spot keeps its direction
# (hysteresis), since the aim point there swaps sides with a small turn (it moves with the lookahead,
# which is short while an obstacle lies ahead) and reversing each time made the robot wiggle in place
BEHIND = math.radians(90.0)


@dataclass(frozen=True)
class PlannerParams:
    """How the planned path is shaped and driven; see ``[teacher]`` in the config."""

    speed: float = default("teacher.speed")
    lookahead: float = default("teacher.lookahead")
    clearance: float = default("teacher.clearance")
    ramp: float = default("teacher.ramp")
    max_linear: float = default("base.max_linear")
    max_angular: float = default("base.max_angular")

    @classmethod
    def from_config(cls, config: Config) -> PlannerParams:
        """The parameters of ``[teacher]``, with the base's limits."""
        t, base = config["teacher"], config["base"]
        return cls(
            speed=min(t["speed"], base["max_linear"]),
            lookahead=t["lookahead"],
            clearance=t["clearance"],
            ramp=t["ramp"],
            max_linear=base["max_linear"],
            max_angular=base["max_angular"],
        )

    def normalised(self, twist: Twist) -> tuple[float, float]:
        """A twist as stick deflections: each component over its limit, clipped to [-1, 1]."""
        return (
            max(-1.0, min(1.0, twist.linear / self.max_linear)),
            max(-1.0, min(1.0, twist.angular / self.max_angular)),
        )

    def difference(self, a: Twist, b: Twist) -> float:
        """The larger of the two normalised component differences between two twists."""
        (al, aa), (bl, ba) = self.normalised(a), self.normalised(b)
        return max(abs(al - bl), abs(aa - ba))


class Planner:
    """Plans the path a careful driver takes through a world and follows it by pure pursuit.

    Around each obstacle it plans the better side; when the robot has already gone round the other
    (safe) side, it keeps to that side instead of dragging it across the obstacle.
    """

    def __init__(
        self, spec: WorldSpec, params: PlannerParams = PlannerParams(), robot: RobotSpec | None = None
    ):
        self.spec, self.params, self.robot = spec, params, robot or RobotSpec()
        self._s = np.arange(0.0, spec.length + DS, DS)
        self._offset, self._swerves = plan_offsets(spec, self._s, params, self.robot)
        self._profiles: dict[frozenset[int], np.ndarray] = {}  # by the swerves taken on the other side

    def profile_for(self, truth: GroundTruth) -> np.ndarray:
        """The offset profile the teacher holds to in ``truth``: the plan, or the other side it took."""
        flipped = frozenset(
            i
            for i, sw in enumerate(self._swerves)
            if sw.other is not None
            and sw.start <= truth.progress <= sw.end
            and (truth.distance - sw.obstacle) * sw.side < -OTHER_SIDE
        )
        if not flipped:
            return self._offset
        if flipped not in self._profiles:
            profile = np.zeros_like(self._s)
            for i, sw in enumerate(self._swerves):
                profile = _merge(profile, sw.other if i in flipped else sw.planned)
            self._profiles[flipped] = profile
        return self._profiles[flipped]

    def offset_at(self, progress: float, profile: np.ndarray | None = None) -> float:
        """The planned lateral offset from the centre line at ``progress`` [m], left positive."""
        return float(np.interp(progress, self._s, self._offset if profile is None else profile))

    def path_point(self, progress: float, profile: np.ndarray | None = None) -> tuple[float, float, float]:
        """The planned path's point and heading at ``progress`` (extended straight past the end)."""
        line = self.spec.line
        s = min(max(progress, 0.0), line.length)
        (x, y), heading = line.points_at(s), float(line.heading_at(s))
        extra = progress - s
        off = self.offset_at(s, profile)
        return (
            float(x) + extra * math.cos(heading) - off * math.sin(heading),
            float(y) + extra * math.sin(heading) + off * math.cos(heading),
            heading,
        )

    def tracking_error(self, truth: GroundTruth) -> tuple[float, float]:
        """How far the robot is off the path it should be on [m] and off that path's heading [rad]."""
        profile, s = self.profile_for(truth), truth.progress
        slope = (self.offset_at(s + DS, profile) - self.offset_at(s - DS, profile)) / (2 * DS)
        heading = float(self.spec.line.heading_at(s)) + math.atan(slope)
        return truth.distance - self.offset_at(s, profile), wrap_angle(truth.yaw - heading)

    def desired_action(self, truth: GroundTruth, turning: float = 0.0) -> Twist:
        """The command a careful person gives in ``truth``: pure pursuit of the planned path.

        Far off the path it aims at a nearer point of it; when the path lies well to the side, or an
        obstacle is close and the path is not straight ahead, it turns on the spot first; pushed
        against an obstacle it backs away from it (drives on when the obstacle is behind).
        ``turning`` is the sign of the turn on the spot the robot is already in (0 for none): while
        the path lies behind it, it keeps turning that way rather than reverse the turn each time the
        aim point crosses behind it.
        """
        p = self.params
        if truth.done:
            return Twist()
        if truth.collision and abs(self._obstacle_bearing(truth)) > math.pi / 2:
            return Twist(p.speed / 2, 0.0)  # hit from behind (turning on the spot): away from it
        if truth.collision or (truth.clearance < 0.1 and self._obstacle_ahead(truth)):
            return Twist(-p.speed / 2, 0.0)  # too close in front: back off before steering round
        profile = self.profile_for(truth)
        lateral = truth.distance - self.offset_at(truth.progress, profile)
        if truth.clearance < 0.15 and self._obstacle_ahead(truth):
            lookahead = 0.1  # right in front of it: aim beside it, not past it
        else:
            lookahead = max(0.25, p.lookahead - max(0.0, abs(lateral) - 0.1))
        tx, ty, _ = self.path_point(truth.progress + lookahead, profile)
        dx, dy = tx - truth.x, ty - truth.y
        c, s = math.cos(truth.yaw), math.sin(truth.yaw)
        fx, fy = c * dx + s * dy, -s * dx + c * dy
        alpha = math.atan2(fy, fx)
        cramped = truth.clearance < 0.12 and abs(alpha) > math.radians(20.0)
        if abs(alpha) > math.radians(60.0) or cramped:
            if turning * alpha < 0.0 and abs(alpha) > BEHIND:
                alpha += math.copysign(2.0 * math.pi, turning)  # the long way round, as it was turning
            return Twist(0.0, math.copysign(min(p.max_angular / 2, 3.0 * abs(alpha)), alpha))
        v = p.speed * max(0.3, 1.0 - abs(alpha) / (math.pi / 2))
        w = v * 2.0 * math.sin(alpha) / max(math.hypot(fx, fy), 1e-3)
        return Twist(v, max(-p.max_angular, min(p.max_angular, w)))

    def _obstacle_ahead(self, truth: GroundTruth) -> bool:
        """True when the nearest obstacle lies within 70 degrees of the robot's heading."""
        return abs(self._obstacle_bearing(truth)) < math.radians(70.0)

    def _obstacle_bearing(self, truth: GroundTruth) -> float:
        """Where the nearest obstacle lies from the robot's heading [rad] (pi when there is none)."""
        if not self.spec.obstacles:
            return math.pi
        o = min(self.spec.obstacles, key=lambda o: math.hypot(o.x - truth.x, o.y - truth.y) - o.radius)
        return wrap_angle(math.atan2(o.y - truth.y, o.x - truth.x) - truth.yaw)


@dataclass(frozen=True)
class Swerve:
    """Where the plan swerves round one obstacle: the planned swerve and the other side's (or None)."""

    start: float
    end: float
    obstacle: float  # the obstacle's offset from the centre line
    side: float  # +1 when the plan passes it on the left, -1 on the right
    planned: np.ndarray
    other: np.ndarray | None


def plan_offsets(
    spec: WorldSpec, s: np.ndarray, params: PlannerParams, robot: RobotSpec
) -> tuple[np.ndarray, list[Swerve]]:
    """The lateral offset profile along ``s``: a smooth swerve around each obstacle near the line.

    Each obstacle in the way gets a plateau at the passing offset (its side plus half the robot plus
    the clearance) over its extent, with cosine ramps of ``params.ramp`` before and after. Of the two
    sides the teacher takes one that keeps the clearance to every obstacle, then the one that makes
    the path least steep (no jump from one side to the other between close obstacles), then the
    larger gap, then the nearer one; the other side stays an alternative where it leaves half the
    clearance.
    """
    offset = np.zeros_like(s)
    placed = [line_footprint(spec, o) for o in spec.obstacles]
    chosen: list[tuple[np.ndarray, np.ndarray, float, float, float, float]] = []
    for s_o, d_o, half_s, half_d in placed:
        need = half_d + robot.width / 2 + params.clearance
        if abs(d_o) >= need:
            continue
        plateau = half_s + robot.length / 2 + 0.1
        options = []
        for target in (d_o + need, d_o - need):
            bump = _bump(s, s_o, plateau, params.ramp, target)
            trial = _merge(offset, bump)
            gap = _min_gap(s, trial, placed, robot)
            steep = round(float(np.max(np.abs(np.diff(trial)))) / (s[1] - s[0]), 1)
            rank = (gap >= params.clearance - 0.01, -steep, round(gap, 3), -abs(target), target)
            options.append((rank, target, trial, bump))
        options.sort(key=lambda o: o[0], reverse=True)
        (_, target, offset, bump), (_, _, _, other_bump) = options
        reach = plateau + params.ramp
        side = math.copysign(1.0, target - d_o)
        chosen.append((bump, other_bump, s_o - reach, s_o + reach, d_o, side))
    swerves = []
    for i, (bump, other_bump, start, end, d_o, side) in enumerate(chosen):
        other = np.zeros_like(s)
        for j, (planned, *_) in enumerate(chosen):
            other = _merge(other, other_bump if i == j else planned)
        safe = _min_gap(s, other, placed, robot) >= params.clearance / 2
        swerves.append(Swerve(start, end, d_o, side, bump, other_bump if safe else None))
    return offset, swerves


def line_footprint(spec: WorldSpec, o: Obstacle) -> tuple[float, float, float, float]:
    """An obstacle in line coordinates: progress, signed offset, half extents along and across [m]."""
    proj = spec.line.project(o.x, o.y)
    if o.shape == "cylinder":
        return proj.progress, proj.distance, o.width / 2, o.width / 2
    rel = o.yaw - proj.heading
    c, s = abs(math.cos(rel)), abs(math.sin(rel))
    return (
        proj.progress,
        proj.distance,
        o.length / 2 * c + o.width / 2 * s,
        o.length / 2 * s + o.width / 2 * c,
    )


def _bump(s: np.ndarray, centre: float, plateau: float, ramp: float, height: float) -> np.ndarray:
    u = np.clip((plateau + ramp - np.abs(s - centre)) / ramp, 0.0, 1.0)
    return height * (0.5 - 0.5 * np.cos(math.pi * u))


def _merge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.where(np.abs(b) > np.abs(a), b, a)


def _min_gap(s: np.ndarray, offset: np.ndarray, placed: Sequence, robot: RobotSpec) -> float:
    """Smallest lateral gap between the robot's side on the path and an obstacle it passes."""
    gap = math.inf
    for s_o, d_o, half_s, half_d in placed:
        near = np.abs(s - s_o) <= half_s + robot.length / 2
        if near.any():
            gap = min(gap, float(np.min(np.abs(offset[near] - d_o))) - half_d - robot.width / 2)
    return gap
