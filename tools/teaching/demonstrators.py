"""The experts' demonstrators: each acts on what its expert's sensor shows, so equal views get equal labels.

The paper trains its experts offline on a database "without conflicting labels". A demonstrator that
followed a route its expert cannot see (the forest's straight route, a look-ahead point out of the
camera's view) taught the same view two actions, and the expert was wrong exactly where it was taught.
So each label here is a function of the expert's own view alone:

- ``ScanAvoider`` (LiDAR, in the forest): the policy's scan (``lidar_view``: its beams over the forward
  field of view, ranges clipped at ``observation.lidar_range_max``). A beam whose return lies in the
  corridor ahead (nearer than ``lookahead`` and within half the body's width plus
  ``teacher.clearance`` of the body's axis) is a threat. With no threat it drives straight on at
  ``teacher.speed``. Otherwise it steers round the nearest threat's obstacle (the returns up to
  ``DEPTH`` behind it): by pure pursuit of the point beside it, that half-width out from its side, on
  the side that needs the smaller swerve (the left within ``TIE``), at the speed the course user drives
  by, ``teacher.speed max(0.3, 1 - |alpha| / 90 deg)`` with ``alpha`` that point's bearing; more than
  60 deg round, it turns on the spot towards it. "Drive straight on, or round the obstacle you see",
  as the careful driver of ``sim.planner`` would with the scan alone.
- ``ViewLineFollower`` (camera, on the line): the painted line as it lies in the camera's view
  (``sim.sight.visible_line``: the run of its centre in view nearest the body), where the policy's
  image shows it (``LINE_PIXELS`` pixels within ``LINE_CONTRAST`` of the line's shade: a sliver at
  the image's edge is too near a blank floor to be told from it). With ``alpha`` the
  line's direction at its nearest visible point and ``(px, py)`` the run's point nearest
  ``teacher.lookahead`` from the body (body frame), it drives at ``teacher.speed max(0.3, 1 -
  |alpha| / 90 deg)`` on the pure-pursuit arc to that point, ``angular = 2 v py / (px^2 + py^2)``,
  clipped to the limit. With no line in the policy's view there is no label; it still brings the robot back
  (pure pursuit of the line it cannot see, ``sim.planner``), and those ticks are not labels.

Neither knows where the course goes beyond its view, so neither law can conflict with itself. What
they do not see decides only when they step in while their expert drives (``takes_over``: the
robot too close to an obstacle, or off the line) and, in the forest, a *shepherd*: while no threat is
in view the executed command also turns the robot gently back along the forest (``shepherd``), so
that demonstrations stay among the obstacles. The shepherd is never a label.
"""

from __future__ import annotations

import math

import numpy as np

from lira_hw.config import Config
from lira_hw.geometry import wrap_angle
from lira_hw.interfaces import Twist
from sim.planner import Planner, PlannerParams
from sim.sight import visible_line

SHEPHERD_GAIN, SHEPHERD_MAX = 0.8, 0.3  # turn rate per rad off the forest's direction; its cap (of the limit)
STEER_TOL = 0.3  # the LiDAR demonstrator steps in when the expert steers this far off (of the limit)
DEPTH = 0.4  # [m] returns this far behind the nearest one in the corridor ahead belong to its obstacle
TIE = 0.02  # [m] swerves this near in size are a tie: it passes on the left
TURN_IN_PLACE = math.radians(60.0)  # a passing point this far round: turn on the spot, as the user does
LINE_CONTRAST = 0.3  # a pixel of the policy's image this near the line's shade shows the line
LINE_PIXELS = 40  # the policy's image shows the line with at least this many such pixels


class ScanAvoider:
    """The LiDAR expert's demonstrator: straight on, or round the nearest obstacle in the corridor
    ahead (the module's docstring states the law). While the expert drives, it takes over (for
    ``hold`` ticks) when a threat is in view and the expert steers more than ``STEER_TOL`` of the
    angular limit from the law, or when the robot comes within ``teacher.min_clearance`` of an
    obstacle: where the way is clear, a little drift costs nothing."""

    sensor = "lidar"
    approaches = True  # its first demonstrations hold course at obstacles (``tools.teaching.pushes``)

    def __init__(self, world, config: Config, *, lookahead: float = 2.0, hold: int = 5) -> None:
        obs, teacher = config["observation"], config["teacher"]
        self.world = world
        self.speed = float(teacher["speed"])
        self.max_angular = float(config["base"]["max_angular"])
        self.min_clearance = float(teacher["min_clearance"])
        self.half = world.robot.width / 2 + float(teacher["clearance"])
        self.range_max = float(obs["lidar_range_max"])
        beams, fov = int(obs["lidar_beams"]), math.radians(float(obs["lidar_fov_deg"]))
        angles = -fov / 2 + (np.arange(beams) + 0.5) * fov / beams  # right to left, as lidar_view
        self._cos, self._sin = np.cos(angles), np.sin(angles)
        self.lookahead, self.hold = lookahead, hold
        self.takeovers, self._left = 0, 0

    def _returns(self, view: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each beam's (forward, left) [m] in the body frame, and whether it returned from anything."""
        r = np.asarray(view, dtype=np.float64) * self.range_max
        return r * self._cos, r * self._sin, r < self.range_max - 1e-9

    def _threat(self, view: np.ndarray) -> tuple[float, float] | None:
        """(forward, left) of the nearest return in the corridor ahead [m], body frame; None if clear."""
        return self._nearest(*self._returns(view))

    def _nearest(self, fx: np.ndarray, fy: np.ndarray, seen: np.ndarray) -> tuple[float, float] | None:
        """``_threat`` of the returns as ``_returns`` gives them."""
        hit = seen & (fx > 0) & (fx < self.lookahead) & (np.abs(fy) < self.half)
        if not hit.any():
            return None
        i = int(np.flatnonzero(hit)[np.argmin(fx[hit])])
        return float(fx[i]), float(fy[i])

    def ahead(self, view: np.ndarray) -> float:
        """How far ahead the nearest return in the corridor ahead is [m]; inf when the way is clear."""
        threat = self._threat(view)
        return math.inf if threat is None else threat[0]

    def label(self, truth, view: np.ndarray) -> Twist:
        """The law's command for the scan ``view`` (``truth`` unused: the scan is all it acts on)."""
        aim = self._passing_point(view)
        if aim is None:
            return Twist(self.speed, 0.0)
        fx, fy = aim
        alpha = math.atan2(fy, fx)
        if abs(alpha) > TURN_IN_PLACE:
            return Twist(0.0, math.copysign(min(self.max_angular / 2, 3.0 * abs(alpha)), alpha))
        speed = self.speed * max(0.3, 1.0 - abs(alpha) / (math.pi / 2))
        angular = 2.0 * speed * math.sin(alpha) / max(math.hypot(fx, fy), 1e-3)
        return Twist(speed, float(np.clip(angular, -self.max_angular, self.max_angular)))

    def _passing_point(self, view: np.ndarray) -> tuple[float, float] | None:
        """Beside the nearest obstacle in the corridor ahead, ``half`` from its nearer side [m], body
        frame; None when the way is clear. The obstacle is the returns within ``DEPTH`` behind the
        nearest one and ``half`` of the corridor's sides."""
        fx, fy, seen = self._returns(view)
        threat = self._nearest(fx, fy, seen)
        if threat is None:
            return None
        near = seen & (fx >= threat[0] - 1e-9) & (fx < threat[0] + DEPTH) & (np.abs(fy) < 2.0 * self.half)
        left, right = float(fy[near].max()) + self.half, float(fy[near].min()) - self.half
        return threat[0], left if abs(left) <= abs(right) + TIE else right

    def drive(self, truth, view: np.ndarray) -> Twist:
        """What it executes while in control: its label."""
        return self.label(truth, view)

    def shepherd(self, truth, view: np.ndarray) -> float:
        """The turn [rad/s] added to what is executed while no threat is in view: back along the forest,
        which the scan does not show (never a label)."""
        if self._threat(view) is not None:
            return 0.0
        off = wrap_angle(truth.yaw - float(self.world.spec.line.heading_at(truth.progress)))
        return float(np.clip(-SHEPHERD_GAIN * off, -SHEPHERD_MAX, SHEPHERD_MAX)) * self.max_angular

    def takes_over(self, truth, executed: Twist, view: np.ndarray) -> bool:
        """True while the demonstrator holds the controls."""
        wrong = (
            self._threat(view) is not None
            and abs(executed.angular - self.label(truth, view).angular) > STEER_TOL * self.max_angular
        )
        if self._left == 0 and (wrong or truth.clearance < self.min_clearance):
            self.takeovers += 1
            self._left = self.hold
        if self._left > 0:
            self._left -= 1
            return True
        return False


class ViewLineFollower:
    """The camera expert's demonstrator: pure pursuit of the line as the camera shows it (the module's
    docstring states the law). It takes over whenever the expert strays (off the line beyond
    ``teacher.distance_tol``, heading beyond ``teacher.heading_tol_deg``, or a command more than
    ``teacher.command_tol`` from its own for ``teacher.patience``), and keeps control for
    ``teacher.hold`` or until the robot is back near the line. Strict, as behavioural cloning wants."""

    sensor = "camera"
    approaches = False  # no obstacles on its line

    def __init__(self, world, config: Config) -> None:
        t = config["teacher"]
        self.world = world
        self.planner = Planner(world.spec, PlannerParams.from_config(config), world.robot)
        self.speed, self.lookahead = float(t["speed"]), float(t["lookahead"])
        self.max_angular = float(config["base"]["max_angular"])
        self.distance_tol, self.heading_tol = float(t["distance_tol"]), math.radians(t["heading_tol_deg"])
        self.command_tol, self.patience, self.hold = (
            float(t["command_tol"]),
            float(t["patience"]),
            float(t["hold"]),
        )
        self.min_clearance = float(t["min_clearance"])
        self.takeovers = 0
        self._until = -math.inf
        self._wrong_since: float | None = None

    def label(self, truth, view: np.ndarray) -> Twist | None:
        """The law's command for the line in the camera's view now; None where the policy's image
        ``view`` (``camera_view``) shows no line."""
        if (np.abs(np.asarray(view) - self.world.spec.line_shade) < LINE_CONTRAST).sum() < LINE_PIXELS:
            return None
        run = visible_line(self.world.spec, (truth.x, truth.y, truth.yaw), self.world.camera)
        if len(run) < 2:
            return None
        ahead = run[min(2, len(run) - 1)] - run[0]
        alpha = math.atan2(ahead[1], ahead[0])
        px, py = run[int(np.argmin(np.abs(np.hypot(run[:, 0], run[:, 1]) - self.lookahead)))]
        speed = self.speed * max(0.3, 1.0 - abs(alpha) / (math.pi / 2))
        d2 = max(px * px + py * py, 1e-6)
        angular = float(np.clip(2.0 * speed * py / d2, -self.max_angular, self.max_angular))
        return Twist(speed, angular)

    def drive(self, truth, view: np.ndarray) -> Twist:
        """What it executes while in control: its label, or with no line in view pure pursuit of the
        line it cannot see (not a label)."""
        label = self.label(truth, view)
        return label if label is not None else self.planner.desired_action(truth)

    def ahead(self, view: np.ndarray) -> float:
        """No obstacles on its line: nothing is ever ahead."""
        return math.inf

    def shepherd(self, truth, view: np.ndarray) -> float:
        """No shepherd on the line: the demonstrator's takeovers keep the robot on it."""
        return 0.0

    def takes_over(self, truth, executed: Twist, view: np.ndarray) -> bool:
        """True while the demonstrator holds the controls."""
        now = truth.stamp
        lateral, heading = self.planner.tracking_error(truth)
        desired = self.drive(truth, view)
        if self.planner.params.difference(executed, desired) <= self.command_tol:
            self._wrong_since = None
        elif self._wrong_since is None:
            self._wrong_since = now
        strays = (
            abs(lateral) > self.distance_tol
            or abs(heading) > self.heading_tol
            or truth.clearance < self.min_clearance
            or (self._wrong_since is not None and now - self._wrong_since >= self.patience - 1e-9)
        )
        holding = now < self._until
        recovering = abs(lateral) > self.distance_tol / 2 or abs(heading) > self.heading_tol / 2
        if strays or (holding and recovering):
            if not holding:
                self.takeovers += 1
            self._until = max(self._until, now + self.hold) if holding else now + self.hold
        return now < self._until


DEMONSTRATORS = {"lidar": ScanAvoider, "camera": ViewLineFollower}
