"""The scripted user: a ``Gamepad`` played by a model of the paper's user, who knows the ground truth.

The user model, the same for every strategy (parameters in ``[teacher]``):

1. Asked (the teach node's decision says ``queried``), it reacts after ``reaction`` seconds. If one
   expert's action is what it would do itself (within ``agree_tol`` of its own command, measured as
   LIRA measures it: the larger component difference over the base's limits; and safe for the
   horizon) and the other expert's is not, it holds green and corrects briefly with blue, so that
   LIRA picks that expert for long-term disambiguation (paper Sect. III-B), and lets go of blue as
   soon as the decision shows LIRA following it (or after ``correction`` seconds when nothing
   does). Green stays held while LIRA follows that expert and it stays within ``release_tol``.
   Otherwise it corrects briefly (local disambiguation): blue with its own command for
   ``correction`` seconds, longer only until the robot is back on a safe course.
2. Unasked, it steps in only for safety, after the same reaction time: a collision predicted within
   ``horizon`` seconds if the robot keeps its command (body within ``collision_margin`` of an
   obstacle), the robot farther than ``course_limit`` from the centre line, or a stall (no progress
   along the course for ``stall`` seconds). It corrects as in 1.
3. Otherwise it leaves the gamepad alone: being off the user's own preferred path is no reason.
4. Stuck (it has held blue ``reset_after`` seconds in all since the robot last got further along the
   course, in one hold or several), it lifts the robot back onto its path at the same progress,
   heading along it (``lift_if_stuck``, called by the simulator between periods, so no tick sees the
   lift and no label comes of it): counted in ``resets``, and the lap counts as failed.

"Its own command" is the ``Planner``'s pure pursuit of the path a careful driver takes; a turn on the
spot keeps the direction the robot is turning in while the path lies behind it. Every
intervention is counted by reason (``asked``, ``safety``, ``stall``) in ``interventions``, every
tick it holds blue in ``corrected_ticks``, and who was driving when it stepped in unasked (the
decision's source: the novice, an expert, the experts' average) in ``unasked_over``.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from lira_hw.config import Config, default
from lira_hw.geometry import wrap_angle
from lira_hw.interfaces import Clock, Gamepad, GamepadState, Twist
from sim.foresight import Foresight
from sim.physics import GroundTruth, SimWorld
from sim.planner import Planner, PlannerParams

REASONS = ("asked", "safety", "stall")
PROGRESS_STEP = 0.05  # [m] along the course that counts as progress (for the stall rule)
SAFE_HEADING = math.radians(45.0)  # a correction ends only with the robot heading along the course
LIFT_STEP = 0.05  # [m] along its path: how far on a lifted robot is set down when a spot is not clear


@dataclass(frozen=True)
class UserParams:
    """How the scripted user reacts and when it steps in; see ``[teacher]`` in the config."""

    reaction: float = default("teacher.reaction")
    correction: float = default("teacher.correction")
    horizon: float = default("teacher.horizon")
    collision_margin: float = default("teacher.collision_margin")
    course_limit: float = default("teacher.course_limit")
    stall: float = default("teacher.stall")
    agree_tol: float = default("teacher.agree_tol")
    release_tol: float = default("teacher.release_tol")
    reset_after: float = default("teacher.reset_after")

    @classmethod
    def from_config(cls, config: Config) -> UserParams:
        """The parameters of ``[teacher]``."""
        t = config["teacher"]
        return cls(**{k: float(t[k]) for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class ExpertView:
    """What the teach node last said (``decision``): whether it asks, each policy's action, the
    expert it follows for long-term disambiguation ("" for none), and who drove."""

    stamp: float
    queried: bool
    names: tuple[str, ...]
    actions: tuple[Twist, ...]
    long_term: str = ""
    source: str = ""

    def action_of(self, name: str) -> Twist | None:
        """The action of the policy called ``name``, if it is in the decision."""
        return dict(zip(self.names, self.actions, strict=False)).get(name)


class TeacherGamepad(Gamepad):
    """A ``Gamepad`` played by the scripted user, reading the sim's ground truth.

    Feed it what the teach node does with ``observe_decision`` (the ``decision`` topic) and
    ``observe_command`` (``cmd_vel``); every ``read()`` decides anew. ``reason`` says why it holds
    blue now.
    """

    def __init__(
        self,
        planner: Planner,
        truth: Callable[[], GroundTruth],
        user: UserParams = UserParams(),
        *,
        period: float = 0.2,
        clock: Clock | None = None,
    ) -> None:
        self.planner = planner
        self.params = planner.params
        self.user = user
        self.foresight = Foresight(planner.spec, planner.robot)
        self._truth = truth
        self._period = period
        self._view: ExpertView | None = None
        self._command = Twist()
        self._feed_lock = threading.Lock()
        self._onset: dict[str, float] = {}  # reason -> since when it holds (for the reaction time)
        self._correcting: str | None = None  # why blue is held now
        self._since = -math.inf
        self._green: str | None = None  # the expert green is held for
        self._best = (-math.inf, -math.inf)  # furthest progress and when it was reached
        self._held_still = 0.0  # seconds it held blue since that progress (for the lift)
        self.reason = ""
        self.interventions: Counter[str] = Counter()
        self.corrected_ticks: Counter[str] = Counter()
        self.unasked_over: Counter[str] = Counter()  # who drove when it stepped in unasked (by source)
        self.resets = 0  # times it lifted the robot back onto the course
        self.world: SimWorld | None = None  # the world it watches, when made by from_config
        self._owned_world: SimWorld | None = None
        super().__init__(clock=clock or (lambda: truth().stamp))

    @classmethod
    def from_config(cls, config: Config, *, world: SimWorld | None = None) -> TeacherGamepad:
        """The user of ``[teacher]`` watching ``world`` (or a new world of ``[sim]``, closed with it)."""
        owned = world is None
        world = world or SimWorld.from_config(config)
        planner = Planner(world.spec, PlannerParams.from_config(config), world.robot)
        pad = cls(
            planner,
            world.ground_truth,
            UserParams.from_config(config),
            period=world.period,
            clock=world.clock,
        )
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
        long_term: str = "",
        source: str = "",
    ) -> None:
        """What the teach node decided at ``stamp``: its query flag, every policy's action, the
        expert it follows for long-term disambiguation, and who drove (the decision's source)."""
        actions = tuple(Twist(float(v), float(w)) for v, w in zip(linear, angular, strict=False))
        with self._feed_lock:
            self._view = ExpertView(stamp, bool(queried), tuple(names), actions, long_term, source)

    def observe_command(self, twist: Twist) -> None:
        """The command the robot executes (``cmd_vel``)."""
        with self._feed_lock:
            self._command = twist

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        if self._owned_world is not None:
            self._owned_world.close()

    # -- the user model

    def _read(self) -> GamepadState:
        truth = self._truth()
        now = truth.stamp
        with self._feed_lock:
            view, command = self._view, self._command
        if view is not None and view.stamp < now - 1.5 * self._period:
            view = None  # the teach node went quiet: nothing it said still holds
        if truth.done:
            self._correcting, self._green, self.reason = None, None, ""
            return GamepadState(stamp=now)
        if truth.progress > self._best[0] + PROGRESS_STEP:
            self._best, self._held_still = (truth.progress, now), 0.0
        desired = self.planner.desired_action(truth, turning=_turning(command))
        due = self._due(truth, view, command, now)
        if self._correcting is None and due is not None:
            self._start(due, truth, desired, view)
        elif self._correcting is not None and self._done_correcting(truth, view, now):
            self._correcting = None
        if self._correcting is None:
            self._green = self._keep_green(desired, view)
        self.reason = self._correcting or ""
        if self._correcting is None:
            return GamepadState(stamp=now, long_term=self._green is not None)
        self.corrected_ticks[self._correcting] += 1
        self._held_still += self._period
        linear, angular = self.params.normalised(desired)
        return GamepadState(
            stamp=now,
            linear=linear,
            angular=angular,
            deadman=True,
            long_term=self._green is not None,
        )

    def lift_if_stuck(self) -> bool:
        """Lift the robot back onto its path once blue has been held ``reset_after`` seconds in all
        without progress; True if it did. Called between control periods, before the sensors are read."""
        truth = self._truth()
        if self.world is None or truth.done or self._held_still < self.user.reset_after - 1e-9:
            return False
        self.world.set_pose(*self._lift_pose(truth))
        self.resets += 1
        self._correcting, self._green, self.reason = None, None, ""
        self._onset.clear()
        self._best, self._held_still = (self.world.ground_truth().progress, truth.stamp), 0.0
        return True

    def _lift_pose(self, truth: GroundTruth) -> tuple[float, float, float]:
        """Where a person sets the robot down: on its path, heading along it, at the first point from
        the robot's progress on that is clear of every obstacle."""
        profile = self.planner.profile_for(truth)
        s = truth.progress
        while True:
            x, y, _ = self.planner.path_point(s, profile)
            x2, y2, _ = self.planner.path_point(s + LIFT_STEP, profile)
            yaw = math.atan2(y2 - y, x2 - x)
            if s >= truth.course_length or self.foresight.gap(x, y, yaw) > self.user.collision_margin:
                return x, y, yaw
            s += LIFT_STEP

    def _due(self, truth: GroundTruth, view: ExpertView | None, command: Twist, now: float) -> str | None:
        """The reason to step in now, once it has held for the reaction time; None if there is none."""
        u = self.user
        conditions = {
            "asked": view is not None and view.queried,
            "safety": truth.collision or abs(truth.distance) > u.course_limit or self._danger(truth, command),
            "stall": now - self._best[1] >= u.stall - 1e-9,
        }
        for reason, holds in conditions.items():
            if not holds:
                self._onset.pop(reason, None)
            elif reason not in self._onset:
                # a query is seen one period after it was made: it has been standing since then
                self._onset[reason] = view.stamp if reason == "asked" and view is not None else now
        for reason in REASONS:
            if reason in self._onset and now - self._onset[reason] >= u.reaction - 1e-9:
                return reason
        return None

    def _danger(self, truth: GroundTruth, command: Twist) -> bool:
        """A collision predicted within the horizon if the robot keeps its command."""
        gap = self.foresight.predicted_gap(
            truth.x, truth.y, truth.yaw, command.linear, command.angular, self.user.horizon
        )
        return gap < self.user.collision_margin

    def _start(self, reason: str, truth: GroundTruth, desired: Twist, view: ExpertView | None) -> None:
        """Take the gamepad: blue, and green too when one expert does what it would do."""
        self._correcting, self._since = reason, truth.stamp
        self.interventions[reason] += 1
        if reason != "asked":
            self.unasked_over[view.source if view is not None else "nobody (no decision)"] += 1
        self._onset.clear()
        self._green = self._agreeing(truth, desired, view) if reason == "asked" else None

    def _done_correcting(self, truth: GroundTruth, view: ExpertView | None, now: float) -> bool:
        """Let go of blue: LIRA follows the expert green was held for, or the correction is over and
        the robot is on a safe course."""
        if self._green is not None and view is not None and view.long_term == self._green:
            return True
        if now - self._since < self.user.correction - 1e-9:
            return False
        self._green = None  # nothing follows the expert: a brief correction like any other
        return self._safe(truth)

    def _safe(self, truth: GroundTruth) -> bool:
        """On a safe course: on the course, heading along it, and not about to hit anything."""
        heading = wrap_angle(truth.yaw - float(self.planner.spec.line.heading_at(truth.progress)))
        ahead = Twist(self.params.speed, 0.0)
        return (
            abs(truth.distance) < self.user.course_limit
            and abs(heading) < SAFE_HEADING
            and not self._danger(truth, ahead)
        )

    def _agreeing(self, truth: GroundTruth, desired: Twist, view: ExpertView | None) -> str | None:
        """The one expert that does what the user would: within ``agree_tol`` of the user's own
        command and, kept for the horizon, into nothing (the other expert not). None otherwise."""
        if view is None:
            return None
        close = [
            name
            for name, action in self._experts(view)
            if self.params.difference(action, desired) < self.user.agree_tol
            and not self._danger(truth, action)
        ]
        return close[0] if len(close) == 1 else None

    def _keep_green(self, desired: Twist, view: ExpertView | None) -> str | None:
        """Green stays held while LIRA follows the chosen expert and it stays within ``release_tol``
        of the user's own command; else the user lets go of it."""
        if self._green is None or view is None:
            return None
        action = view.action_of(self._green)
        if view.long_term != self._green or action is None:
            return None
        return self._green if self.params.difference(action, desired) < self.user.release_tol else None

    @staticmethod
    def _experts(view: ExpertView) -> list[tuple[str, Twist]]:
        return [(n, a) for n, a in zip(view.names, view.actions, strict=False) if "novice" not in n.lower()]


def _turning(command: Twist) -> float:
    """The sign of the robot's turn on the spot (0 when it is not turning on the spot)."""
    return math.copysign(1.0, command.angular) if command.linear == 0.0 and command.angular != 0.0 else 0.0
