"""The simulation as a node on the bus: sensors, joy, odometry, ground truth and clock out; cmd_vel in.

The camera goes out as a driver's does, as ``image/compressed`` (JPEG) and as the policy's ``image``;
the simulated camera renders at the policy's size, so both carry the same small picture.

Lockstep (``sim.lockstep``): per control period it publishes every sensor, then ``clock``, waits for
the first ``cmd_vel`` after that clock (and, once a teach node publishes decisions, for its decision
too, so the teacher's next move never depends on which message won a race), then steps one period.
While a teach node is alive (its claim token, ``Session.claim("teach")``) it waits as long as it takes, so a
slow machine gives the same run as a fast one; with no command within ``sim.step_timeout`` and no
teach node alive (a plain controller, or a teach node that died) it steps anyway and the base's
watchdog applies, except at tick 0, which it offers again until a controller answers, so a
slow-starting teach node misses nothing. A controller answers each clock once (command, then its
decision stamped with the clock's time). Realtime: the same cycle paced by the wall clock. In
lockstep a run repeats exactly for a seed.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from lira_hw import bus, frames, msgs
from lira_hw.backends import open_device
from lira_hw.config import Config
from lira_hw.gamepad_profile import GamepadProfile, get_profile
from lira_hw.interfaces import Gamepad, Twist
from sim.course import PUBLISH_EVERY, course_markers
from sim.devices import SimBase, SimCamera, SimLidar, acquire_world, release_world
from sim.gamepad import TeacherGamepad
from sim.physics import GroundTruth

LOG = logging.getLogger(__name__)
GAMEPADS = ("teacher", "hw", "none")


def ground_truth_to_msg(truth: GroundTruth) -> Any:
    """``lira_msgs/msg/GroundTruth`` of a ``GroundTruth``."""
    return msgs.T["lira_msgs/msg/GroundTruth"](
        stamp=msgs.time_msg(truth.stamp),
        world=truth.world,
        seed=int(truth.seed),
        x=float(truth.x),
        y=float(truth.y),
        yaw=float(truth.yaw),
        distance=float(truth.distance),
        progress=float(truth.progress),
        course_length=float(truth.course_length),
        collision=bool(truth.collision),
        collisions=int(truth.collisions),
        done=bool(truth.done),
    )


class _Arrivals:
    """Counts arrivals of a topic and keeps the latest value; the stepping loop waits on it."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self.count = 0
        self.value: Any = None

    def put(self, value: Any) -> None:
        with self._cond:
            self.value = value
            self.count += 1
            self._cond.notify_all()

    def wait_beyond(self, count: int, timeout: float, stop: threading.Event) -> bool:
        """True once more than ``count`` arrived; False after ``timeout`` s or when ``stop`` is set."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self.count <= count:
                left = deadline - time.monotonic()
                if left <= 0 or stop.is_set():
                    return False
                self._cond.wait(min(left, 0.05))
            return True


class SimNode:
    """One simulated robot on the bus, built from the config; ``run()`` it (in a thread if you like).

    ``gamepad`` is ``"teacher"`` (the scripted teacher), ``"hw"`` (a real pad through the hw backend)
    or ``"none"``. ``truth`` is the latest ground truth, ``ticks`` the periods stepped so far.
    """

    def __init__(self, config: Config, *, gamepad: str = "teacher", stop: threading.Event | None = None):
        if gamepad not in GAMEPADS:
            raise ValueError(f"gamepad must be one of {', '.join(GAMEPADS)}, got {gamepad!r}")
        self.config = config
        self.stop_event = stop or threading.Event()
        self.lockstep = bool(config["sim"]["lockstep"])
        self.step_timeout = float(config["sim"]["step_timeout"])
        self.world = acquire_world(config, stepper=False)  # the robot's world; this node steps it
        self._holds_world = True
        self.base = SimBase.from_config(config, world=self.world)
        self.lidar = SimLidar(self.world)
        self.camera = SimCamera(self.world)
        self.gamepad: Gamepad | None = None
        try:
            if gamepad == "teacher":
                self.gamepad = TeacherGamepad.from_config(config, world=self.world)
            elif gamepad == "hw":
                self.gamepad = open_device("hw", "gamepad", config)  # type: ignore[assignment]
        except Exception:
            self.close()
            raise
        self.profile: GamepadProfile = get_profile(config["gamepad"]["profile"])
        self.truth = self.world.ground_truth()
        self.ticks = 0
        self.timeouts = 0  # periods stepped without a cmd_vel once a controller answered (lockstep)
        self.slow_ticks = 0  # step_timeouts waited out for a teach node that is alive but slow
        self._cmd = _Arrivals()
        self._decision = _Arrivals()
        self._await_decisions = False
        self._answered = False
        self._leds = False

    # -- bus callbacks (zenoh threads: tiny)

    def _on_cmd_vel(self, msg: Any) -> None:
        self._cmd.put(msgs.msg_to_twist(msg))

    def _on_decision(self, msg: Any) -> None:
        if isinstance(self.gamepad, TeacherGamepad):
            self.gamepad.observe_decision(
                msgs.seconds(msg.stamp),
                msg.queried,
                msg.policy_names,
                msg.policy_linear,
                msg.policy_angular,
                msg.long_term_expert,
                msg.source,
            )
        self._decision.put(msg)

    def _on_leds(self, msg: Any) -> None:
        self._leds = bool(msg.data)

    # -- running

    def run(self, max_ticks: int | None = None) -> int:
        """Step until the course is done, ``stop`` is set or ``max_ticks``; closes everything; 0."""
        try:
            with bus.open_session(self.config, "lira_sim") as session:
                self._loop(session, max_ticks)
        finally:
            self.close()
        return 0

    def start(self, max_ticks: int | None = None) -> threading.Thread:
        """``run()`` in a daemon thread; set ``stop_event`` (or let the course end) to finish it."""
        thread = threading.Thread(target=self.run, args=(max_ticks,), name="sim-node", daemon=True)
        thread.start()
        return thread

    def _loop(self, session: bus.Session, max_ticks: int | None) -> None:
        topics = ("scan", "image/compressed", "image", "odom", "tf", "ground_truth", "clock", "course")
        quality = self.config["camera"]["jpeg_quality"]
        pubs = {name: session.publisher(name) for name in topics}
        course = course_markers(self.world.spec)
        static = session.publisher("tf_static")  # latched: kept for late subscribers
        static.put(frames.static_transforms(self.config, self.world.clock()))
        joy = session.publisher("joy") if self.gamepad is not None else None
        for device in ("base", "lidar", "camera", *(("gamepad",) if self.gamepad else ())):
            session.presence(device)
        session.subscribe("cmd_vel", self._on_cmd_vel)
        session.subscribe("decision", self._on_decision)
        session.subscribe("leds", self._on_leds)
        period, start, waiting = self.world.period, time.monotonic(), False
        offered: tuple[int, int] | None = None  # cmd_vel and decisions counted when tick 0 was first offered
        while not self.stop_event.is_set():
            if isinstance(self.gamepad, TeacherGamepad):
                self.gamepad.lift_if_stuck()  # between periods: no sensor, decision or label sees it
            t = self.world.clock()
            self.truth = self.world.ground_truth()
            pubs["scan"].put(msgs.scan_to_msg(self.lidar.read()))
            frame = self.camera.read()  # the policy's view already: the camera renders at its size
            pubs["image/compressed"].put(msgs.frame_to_compressed(frame, quality))  # as a driver does
            pubs["image"].put(msgs.frame_to_image(frame))
            odom = self.base.odometry()
            pubs["odom"].put(msgs.odometry_to_msg(odom))
            pubs["tf"].put(msgs.odometry_to_tf(odom))
            pubs["ground_truth"].put(ground_truth_to_msg(self.truth))
            if self.ticks % PUBLISH_EVERY == 0:
                pubs["course"].put(course)
            if joy is not None and self.gamepad is not None:
                state = self.gamepad.read()
                axes, buttons = (state.axes, state.buttons) if state.axes else self.profile.encode(state)
                joy.put(msgs.joy_to_msg(t, axes, buttons))
            if offered is None or self.ticks > 0:
                offered = (self._cmd.count, self._decision.count)
            # an answer to any offer of tick 0 counts: the controller answers each clock only once
            seen_cmd, seen_decision = offered
            pubs["clock"].put(msgs.clock_msg(t))
            if self.truth.done or (max_ticks is not None and self.ticks >= max_ticks):
                break
            if self.lockstep:
                answered = self._await_tick(session, seen_cmd, seen_decision)
                if self.stop_event.is_set():
                    break
                if not answered and self.ticks == 0:
                    if not waiting:
                        LOG.info("lockstep: waiting for a controller to answer the clock on cmd_vel")
                    waiting = True
                    continue  # no controller yet: offer tick 0 again rather than run ahead of it
            else:
                self._pace(start + (self.ticks + 1) * period, seen_cmd)
            self.base.indicate(self._leds)
            self.world.step()
            self.ticks += 1
        self.base.stop()

    def _await_tick(self, session: bus.Session, seen_cmd: int, seen_decision: int) -> bool:
        """Lockstep: the tick's cmd_vel (and decision, when there is a teach node); False on timeout.

        At the first answered tick it also waits for a decision: if one comes, a teach node is there
        and every later tick waits for its decision too; if none, the controller is a plain one.
        """
        if not self._arrival(session, self._cmd, seen_cmd, patient=self._answered):
            # waiting for a controller to appear, or being stopped, is no timeout
            self.timeouts += self._answered and not self.stop_event.is_set()
            return False
        self._drive(self._cmd.value)
        first = not self._answered
        self._answered = True
        if self._await_decisions or first:
            self._await_decisions = self._arrival(session, self._decision, seen_decision, patient=True)
        return True

    def _arrival(self, session: bus.Session, arrivals: _Arrivals, seen: int, *, patient: bool) -> bool:
        """Wait ``step_timeout`` for the next arrival, and on (if ``patient``) while a teach node is
        alive; False when none came (or ``stop`` was set)."""
        while not arrivals.wait_beyond(seen, self.step_timeout, self.stop_event):
            if not patient or self.stop_event.is_set() or "teach" not in session.nodes():
                return False
            self.slow_ticks += 1
        return True

    def _pace(self, deadline: float, seen_cmd: int) -> None:
        """Realtime: wait for the wall clock, then execute the newest cmd_vel of this period."""
        while not self.stop_event.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                break
            time.sleep(min(left, 0.05))
        if self._cmd.count > seen_cmd:
            self._drive(self._cmd.value)

    def _drive(self, twist: Twist) -> None:
        executed = self.base.drive(twist.linear, twist.angular)
        if isinstance(self.gamepad, TeacherGamepad):
            self.gamepad.observe_command(executed)

    def stop(self) -> None:
        """Ask ``run()`` to finish after the current period."""
        self.stop_event.set()

    def close(self) -> None:
        """Stop the base and close the devices and the world; idempotent."""
        for device in (self.base, getattr(self, "lidar", None), getattr(self, "camera", None), self.gamepad):
            if device is not None:
                device.close()
        if self._holds_world:
            self._holds_world = False
            release_world(self.world)

    def __enter__(self) -> SimNode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_node(
    config: Config,
    *,
    gamepad: str = "teacher",
    stop: threading.Event | None = None,
    max_ticks: int | None = None,
) -> int:
    """``lira-hw up --backend sim``: the world of ``[sim]`` on the bus until done, stopped or max_ticks."""
    node = SimNode(config, gamepad=gamepad, stop=stop)
    spec = node.world.spec
    LOG.info(
        "sim %s seed %d: %.0f m, %d obstacles, %s",
        spec.name,
        spec.seed,
        spec.length,
        len(spec.obstacles),
        "lockstep" if node.lockstep else "realtime",
    )
    code = node.run(max_ticks)
    LOG.info("sim finished after %d ticks: %s", node.ticks, node.truth)
    return code
