"""``lira-hw teach``: LIRA on the bus. Reads the sensors and the gamepad, decides, commands the base.

It ticks at ``teach.rate`` on the wall clock, or on the simulator's ``clock`` (lockstep: one decision
per sim period), as its ``TimeSource`` (``teach.clock``) says. Every tick publishes ``cmd_vel``, a
``decision`` and the query light (``leds``). It never drives on a stale or missing sensor: it commands
zero and says why in the decision. On exit it commands zero.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lira_hw import bus, msgs, tls
from lira_hw.config import Config
from lira_hw.config import choices as config_choices
from lira_hw.errors import LiraError
from lira_hw.gamepad_profile import get_profile
from lira_hw.interfaces import Twist
from lira_hw.learning.observation import camera_view, lidar_view
from lira_hw.learning.strategy import Decision, HumanInput, Strategy
from lira_hw.time_source import TimeSource
from lira_hw.timing import Deadline

LOG = logging.getLogger(__name__)

SENSORS = {"lidar": "scan", "camera": "image"}  # sensor -> topic
SENSOR_WAIT = 2.0  # [s] of wall time to wait for a lockstep tick's sensors (sent before its clock)


@dataclass(frozen=True)
class Tick:
    """One tick's outcome: the decision (None when a sensor was stale) and the command sent."""

    stamp: float
    decision: Decision | None
    command: Twist
    reason: str


class TeachNode:
    """Runs a ``Strategy`` on bus data; ``run()`` until ``stop`` is set, ``tick()`` for one decision."""

    def __init__(self, session: bus.Session, config: Config, strategy: Strategy) -> None:
        self.config = config
        self.strategy = strategy
        self.period = 1.0 / float(config["teach"]["rate"])
        self.stale_after = float(config["teach"]["stale_after"])
        self.profile = get_profile(config["gamepad"]["profile"])
        self.sensors = {sensor: session.latest(topic) for sensor, topic in SENSORS.items()}
        self.joy = session.latest("joy")
        self.time = TimeSource(config["teach"]["clock"], session.latest("clock"), self.period)
        self._cmd = session.publisher("cmd_vel")
        self._decision = session.publisher("decision")
        self._leds = session.publisher("leds")
        self.ticks = 0
        self.stale_ticks = 0
        self.on_tick: Callable[[Tick], None] | None = None

    # -- one decision

    def tick(self, stamp: float) -> Tick:
        """Decide at ``stamp`` (the time source's time) from the latest data; publish the outcome."""
        started = time.monotonic()
        obs, why = self._observation(stamp)
        if obs is None:
            self.stale_ticks += 1
            result = Tick(stamp, None, Twist(), why)
            self._publish(
                stamp, Twist(), msgs.decision_msg(stamp, strategy=self.strategy.name, reason=why), False
            )
        else:
            decision = self.strategy.decide(obs, self._human(stamp))
            fields = decision.to_msg_fields()
            took = time.monotonic() - started
            if not self.time.sim and took > self.stale_after:  # a starved machine: the command is stale
                fields.update(linear=0.0, angular=0.0, reason=f"{decision.reason}; took {took:.2f} s: stop")
            command = Twist(fields["linear"], fields["angular"])
            result = Tick(stamp, decision, command, fields["reason"])
            self._publish(stamp, command, msgs.decision_msg(stamp, **fields), decision.queried)
        self.ticks += 1
        if self.on_tick is not None:
            self.on_tick(result)
        return result

    def _publish(self, stamp: float, command: Twist, decision: Any, queried: bool) -> None:
        # cmd_vel first: in lockstep the simulator steps on it, and waits for the decision too. A
        # tick on the sim's clock is simulated time: no hardware driver obeys what it sends (or its
        # session's mark when that says simulated).
        sim = self.time.sim or None
        self._cmd.put(msgs.twist_to_msg(command), simulated=sim)
        self._decision.put(decision)
        self._leds.put(msgs.bool_msg(queried), simulated=sim)

    def _fresh(self, latest: bus.Latest, stamp: float) -> tuple[Any | None, str]:
        """The latest message if it is fresh at ``stamp``; else None and why."""
        value = latest.get()
        if value is None:
            return None, "none yet"
        msg, _ = value
        age = self.time.age(latest, msg, stamp)
        if age > self.stale_after:
            return None, f"{age:.2f} s old"
        return msg, ""

    def _observation(self, stamp: float) -> tuple[dict[str, Any] | None, str]:
        obs, problems = {}, []
        for sensor, latest in self.sensors.items():
            msg, why = self._fresh(latest, stamp)
            if msg is None:
                problems.append(f"{SENSORS[sensor]} {why}")
                continue
            if sensor == "lidar":
                obs[sensor] = lidar_view(msgs.msg_to_scan(msg), self.config)
            else:
                obs[sensor] = camera_view(msgs.image_to_frame(msg), self.config)
        if problems:
            return None, "stale or missing sensor: " + ", ".join(problems) + ": stop"
        return obs, ""

    def _human(self, stamp: float) -> HumanInput:
        """The person's input; a silent or unplugged gamepad is no input, never a stuck command."""
        msg, _ = self._fresh(self.joy, stamp)
        if msg is None:
            return HumanInput()
        state = self.profile.decode(tuple(msg.axes), tuple(msg.buttons), stamp)
        return HumanInput.from_gamepad(state, self.config)

    # -- running

    def run(self, stop: threading.Event, max_ticks: int | None = None) -> None:
        """Tick on the time source until ``stop`` (or ``max_ticks``); command zero at the end."""
        try:
            while not stop.is_set() and (max_ticks is None or self.ticks < max_ticks):
                stamp = self.time.next_tick(stop)
                if stamp is None:
                    continue
                if self.time.sim:
                    self._await_sensors(stamp, stop)
                self.tick(stamp)
        finally:
            self.stop_robot()

    def _await_sensors(self, stamp: float, stop: threading.Event) -> None:
        """In lockstep, the sensors of tick ``stamp`` may still be on their way: wait briefly for them."""
        deadline = Deadline(SENSOR_WAIT)  # a loaded machine delays them; a lost one costs this
        for latest in (*self.sensors.values(), self.joy):
            if latest.count == 0 and latest is self.joy:
                continue  # no gamepad on this bus
            while not stop.is_set() and latest.wait(0.05, newer_than=stamp) is None:
                if deadline.expired:
                    return

    def stop_robot(self) -> None:
        """Command zero and turn the query light off."""
        self._cmd.put(msgs.twist_to_msg(Twist()))
        self._leds.put(msgs.bool_msg(False))


# ---------------------------------------------------------------------------------------------
# Command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw teach``."""
    parser.add_argument("--policies", metavar="DIR", help="policy set (default: teach.policies)")
    parser.add_argument(
        "--strategy", choices=config_choices("teach.strategy"), help="default: teach.strategy"
    )
    parser.add_argument(
        "--save",
        metavar="DIR",
        help="keep the taught policy set here: saved while teaching (teach.autosave) and on exit; "
        "a set already there is resumed",
    )
    parser.add_argument("--max-ticks", type=int, help="stop after this many decisions")


def run(args: argparse.Namespace, config: Config) -> int:
    """Teach the novice on the bus until Ctrl-C (experts are trained with ``lira-hw expert``)."""
    from lira_hw.learning.policy_set import load_policy_set
    from lira_hw.learning.strategy import make_strategy
    from lira_hw.nodes.autosave import Autosaver, resume

    tls.may_command(config["bus"])
    policies = Path(args.policies or config["teach"]["policies"])
    if args.save:
        policy_set, origin = resume(policies, args.save, config)
        LOG.warning(origin)
    else:
        policy_set = load_policy_set(policies, config)
    from lira_hw.learning.encoders import single_threaded  # torch: loaded with the policies

    single_threaded()
    strategy = make_strategy(
        args.strategy or config["teach"]["strategy"], policy_set.experts, policy_set.novice, config
    )
    stop = threading.Event()
    saver = None
    try:
        with bus.open_session(config, "lira_teach") as session:
            session.claim("teach")  # a refused second teach node saves nothing
            saver = Autosaver(args.save, policy_set.experts, strategy.novice, config) if args.save else None
            node = TeachNode(session, config, strategy)
            node.on_tick = saver.on_tick if saver else None
            LOG.warning("teaching with %s on %s (Ctrl-C to stop)", strategy.name, session.prefix)
            with contextlib.suppress(KeyboardInterrupt):  # run() commands zero; save what was taught
                node.run(stop, args.max_ticks)
    finally:
        if saver is not None:
            saver.close()
    if saver is not None:
        if not saver.last_ok:
            raise LiraError(f"could not save the taught policies to {args.save} (see the log above)")
        print(f"saved the taught policies to {args.save} (novice: {strategy.novice.size} points)")
    return 0
