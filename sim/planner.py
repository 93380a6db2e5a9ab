"""The scripted teacher: what a careful person would command, and when they would take the gamepad.

``Teacher`` plans, once per world, a lateral offset from the centre line along the progress: zero on
the open line, a smooth swerve to pass each obstacle at a safe gap and back. ``desired_action(truth)``
follows that path by pure pursuit; it depends on the ground truth alone, so demonstrations can call it
in-process. ``TeacherGamepad`` is a ``Gamepad`` that holds blue (deadman) and steers when the robot
asks, or when the executed command or the pose goes wrong beyond ``[teacher]`` tolerances, and holds
green (long-term) while exactly one expert's action agrees with its own.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from lira_hw.config import Config
from lira_hw.interfaces import Clock, Frame, Gamepad, GamepadState, Scan, Twist
from sim.physics import GroundTruth, RobotSpec, SimWorld
from sim.world import Obstacle, WorldSpec

DS = 0.05  # [m] resolution of the planned offset profile
OTHER_SIDE = 0.1  # [m] the robot has taken an obstacle's other side once that far over its middle


@dataclass(frozen=True)
class TeacherParams:
    """How the teacher drives and how patient it is; see ``[teacher]`` in the config."""

    speed: float = 0.2
    lookahead: float = 0.45
    clearance: float = 0.2
    ramp: float = 1.3
    distance_tol: float = 0.25
    heading_tol: float = math.radians(45.0)
    min_clearance: float = 0.1
    command_tol: float = 0.5
    patience: float = 0.6
    hold: float = 1.0
    agree_tol: float = 0.15
    max_linear: float = 0.2
    max_angular: float = math.radians(210.0)

    @classmethod
    def from_config(cls, config: Config) -> TeacherParams:
        """The parameters of ``[teacher]``, with the base's limits."""
        t, base = config["teacher"], config["base"]
        return cls(
            speed=min(t["speed"], base["max_linear"]),
            lookahead=t["lookahead"],
            clearance=t["clearance"],
            ramp=t["ramp"],
            distance_tol=t["distance_tol"],
            heading_tol=math.radians(t["heading_tol_deg"]),
            min_clearance=t["min_clearance"],
            command_tol=t["command_tol"],
            patience=t["patience"],
            hold=t["hold"],
            agree_tol=t["agree_tol"],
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


class Teacher:
    """Plans the path a careful driver takes through a world and follows it by pure pursuit.

    Around each obstacle it plans the better side; when the robot has already gone round the other
    (safe) side, the teacher keeps to that side instead of dragging it across the obstacle.
    """

    def __init__(
        self, spec: WorldSpec, params: TeacherParams = TeacherParams(), robot: RobotSpec | None = None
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
        return truth.distance - self.offset_at(s, profile), wrap(truth.yaw - heading)

    def desired_action(self, truth: GroundTruth) -> Twist:
        """The command a careful person gives in ``truth``: pure pursuit of the planned path.

        Far off the path it aims at a nearer point of it; when the path lies well to the side, or an
        obstacle is close and the path is not straight ahead, it turns on the spot first; pushed
        against an obstacle it backs off.
        """
        p = self.params
        if truth.done:
            return Twist()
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
            return Twist(0.0, math.copysign(min(p.max_angular / 2, 3.0 * abs(alpha)), alpha))
        v = p.speed * max(0.3, 1.0 - abs(alpha) / (math.pi / 2))
        w = v * 2.0 * math.sin(alpha) / max(math.hypot(fx, fy), 1e-3)
        return Twist(v, max(-p.max_angular, min(p.max_angular, w)))

    def _obstacle_ahead(self, truth: GroundTruth) -> bool:
        """True when the nearest obstacle lies within 70 degrees of the robot's heading."""
        if not self.spec.obstacles:
            return False
        o = min(self.spec.obstacles, key=lambda o: math.hypot(o.x - truth.x, o.y - truth.y) - o.radius)
        return abs(wrap(math.atan2(o.y - truth.y, o.x - truth.x) - truth.yaw)) < math.radians(70.0)


def wrap(angle: float) -> float:
    """An angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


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
    spec: WorldSpec, s: np.ndarray, params: TeacherParams, robot: RobotSpec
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
    placed = [_footprint(spec, o) for o in spec.obstacles]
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


def _footprint(spec: WorldSpec, o: Obstacle) -> tuple[float, float, float, float]:
    """An obstacle in line coordinates: progress, signed offset, half extents along and across."""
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


@dataclass(frozen=True)
class ExpertView:
    """What the teach node last said: whether it asks, and each policy's action (from ``decision``)."""

    stamp: float
    queried: bool
    names: tuple[str, ...]
    actions: tuple[Twist, ...]


class TeacherGamepad(Gamepad):
    """A ``Gamepad`` played by the scripted teacher, reading the sim's ground truth.

    Feed it what the teach node does with ``observe_decision`` (the ``decision`` topic) and
    ``observe_command`` (``cmd_vel``); every ``read()`` decides anew. ``reason`` says why it holds
    blue, ``takeovers`` counts how often it took control.
    """

    def __init__(
        self,
        teacher: Teacher,
        truth: Callable[[], GroundTruth],
        *,
        period: float = 0.2,
        clock: Clock | None = None,
    ) -> None:
        self.teacher = teacher
        self.params = teacher.params
        self._truth = truth
        self._period = period
        self._view: ExpertView | None = None
        self._command: Twist | None = None
        self._feed_lock = threading.Lock()
        self._until = -math.inf
        self._wrong_since: float | None = None
        self._green: str | None = None
        self.reason = ""
        self.takeovers = 0
        self.world: SimWorld | None = None  # the world it watches, when made by from_config
        self._owned_world: SimWorld | None = None
        super().__init__(clock=clock or (lambda: truth().stamp))

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> TeacherGamepad:
        """The teacher of ``[teacher]`` watching ``world`` (or a new world of ``[sim]``, closed with it)."""
        owned = world is None
        world = world or SimWorld.from_config(config)
        teacher = Teacher(world.spec, TeacherParams.from_config(config), world.robot)
        pad = cls(teacher, world.ground_truth, period=world.period, clock=world.clock)
        pad.world = world
        pad._owned_world = world if owned else None
        return pad

    def observe_decision(
        self,
        stamp: float,
        queried: bool,
        names: Sequence[str],
        linear: Sequence[float],
        angular: Sequence[float],
    ) -> None:
        """What the teach node decided at ``stamp``: its query flag and every policy's action."""
        actions = tuple(Twist(float(v), float(w)) for v, w in zip(linear, angular, strict=False))
        with self._feed_lock:
            self._view = ExpertView(stamp, bool(queried), tuple(names), actions)

    def observe_command(self, twist: Twist) -> None:
        """The command the robot executes (``cmd_vel``)."""
        with self._feed_lock:
            self._command = twist

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        if self._owned_world is not None:
            self._owned_world.close()

    def _read(self) -> GamepadState:
        truth = self._truth()
        now, p = truth.stamp, self.params
        desired = self.teacher.desired_action(truth)
        with self._feed_lock:
            view, command = self._view, self._command
        if view is not None and view.stamp < now - 1.5 * self._period:
            view = None  # the teach node went quiet: nothing it said still holds
        reasons = self._reasons(truth, desired, view, command)
        lateral, heading = self.teacher.tracking_error(truth)
        holding = now < self._until
        recovering = abs(lateral) > p.distance_tol / 2 or abs(heading) > p.heading_tol / 2
        if reasons or (holding and recovering):
            if not holding:
                self.takeovers += 1
            self._until = max(self._until, now + p.hold) if holding else now + p.hold
            self.reason = ", ".join(reasons) or self.reason
        deadman = now < self._until
        if not deadman:
            self.reason = ""
        self._green = self._long_term(desired, view)
        linear, angular = p.normalised(desired) if deadman and not truth.done else (0.0, 0.0)
        return GamepadState(
            stamp=now, linear=linear, angular=angular, deadman=deadman, long_term=self._green is not None
        )

    def _reasons(
        self, truth: GroundTruth, desired: Twist, view: ExpertView | None, command: Twist | None
    ) -> list[str]:
        p = self.params
        reasons = []
        if view is not None and view.queried:
            reasons.append("asked")
        lateral, heading = self.teacher.tracking_error(truth)
        if abs(lateral) > p.distance_tol:
            reasons.append(f"{lateral:+.2f} m off the path")
        if abs(heading) > p.heading_tol:
            reasons.append(f"heading {math.degrees(heading):+.0f} deg off")
        if truth.clearance < p.min_clearance:
            reasons.append(f"{truth.clearance:.2f} m from an obstacle")
        if command is not None and p.difference(command, desired) > p.command_tol:
            if self._wrong_since is None:
                self._wrong_since = truth.stamp
            if truth.stamp - self._wrong_since >= p.patience - 1e-9:
                reasons.append("wrong command")
        else:
            self._wrong_since = None
        return reasons

    def _long_term(self, desired: Twist, view: ExpertView | None) -> str | None:
        """The expert to keep with green: the one that agrees with me, while it still does."""
        if view is None:
            return None
        agreeing = [
            name
            for name, action in zip(view.names, view.actions, strict=False)
            if "novice" not in name.lower()
            and self.params.difference(action, desired) < self.params.agree_tol
        ]
        if self._green in agreeing:
            return self._green
        return agreeing[0] if len(agreeing) == 1 else None


@dataclass(frozen=True)
class DriveResult:
    """How a run went: ticks, sim and wall time, RMS and largest distance to the centre line, collisions."""

    ticks: int
    sim_time: float
    wall_time: float
    rms_distance: float
    max_distance: float
    min_clearance: float
    collisions: int
    done: bool


def drive(
    world: SimWorld,
    teacher: Teacher,
    *,
    max_ticks: int | None = None,
    on_tick: Callable[[GroundTruth, Scan, Frame, Twist], None] | None = None,
) -> DriveResult:
    """Let the teacher alone drive ``world`` in-process until the course is done (or ``max_ticks``).

    Each tick renders the sensors as the robot would see them and passes them with the teacher's
    action to ``on_tick`` (demonstrations for behavioural cloning). Without ``max_ticks`` it gives
    up after four times the course's length at the teacher's speed.
    """
    if max_ticks is None:
        max_ticks = int(4 * world.spec.length / (teacher.params.speed * world.period))
    start = time.perf_counter()
    distances: list[float] = []
    clearance, ticks = math.inf, 0
    truth = world.ground_truth()
    while not truth.done and ticks < max_ticks:
        scan, frame = world.scan(), world.image()
        action = teacher.desired_action(truth)
        if on_tick is not None:
            on_tick(truth, scan, frame, action)
        distances.append(truth.distance)
        clearance = min(clearance, truth.clearance)
        world.command = action
        world.step()
        ticks += 1
        truth = world.ground_truth()
    d = np.asarray(distances or [0.0])
    return DriveResult(
        ticks=ticks,
        sim_time=truth.stamp,
        wall_time=time.perf_counter() - start,
        rms_distance=float(np.sqrt(np.mean(d**2))),
        max_distance=float(np.max(np.abs(d))),
        min_clearance=clearance,
        collisions=truth.collisions,
        done=truth.done,
    )
