"""One lap of the simulated course over the real bus, in lockstep: the sim node and the teach node.

The simulator (``sim.node.SimNode``) runs in a thread with its own zenoh session; the teach node
runs here with another, and an optional recorder with a third, exactly as separate processes would.
A lap is either *teaching* (the scripted teacher holds the gamepad) or *evaluation* (nobody at the
gamepad, and the novice alone drives). Every tick is kept with the ground truth of that moment, so
summaries and plots need no log parsing.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw import bus, msgs
from lira_hw.config import Config
from lira_hw.learning.strategy import Strategy
from lira_hw.nodes.teach import TeachNode, Tick
from sim.gamepad import PROGRESS_STEP  # progress as the scripted user counts it

STALL = 20.0  # [s] of sim time without progress after which a lap alone has failed
# [m] from the centre line beyond which the robot has left the course: passing an obstacle takes
# about 0.5 m (half the obstacle, half the robot and the teacher's clearance).
OFF_COURSE = 0.75
# [s] held without progress: a tick at which the person has held the gamepad this long since the
# robot last got PROGRESS_STEP further along the course (a turn on the spot of 90 degrees takes 1 s)
NO_PROGRESS = 1.0


@dataclass(frozen=True)
class TickRecord:
    """One tick: where the robot was (ground truth) and who drove."""

    stamp: float
    x: float
    y: float
    distance: float
    progress: float
    source: str
    queried: bool
    label_source: str
    novice_unsure: bool | None = None  # the novice's s at or above theta (None: not in the decision)


@dataclass
class Lap:
    """The outcome of one lap: its ticks, and the course's verdict."""

    teaching: bool
    ticks: list[TickRecord] = field(default_factory=list)
    collisions: int = 0
    finished: bool = False
    course_length: float = 0.0
    wall_time: float = 0.0
    driving_time: float = 0.0  # wall time from the first tick to the last: without set-up and close
    stale_ticks: int = 0
    step_timeouts: int = 0  # lockstep periods the simulator stepped without the teach node's answer
    interventions: Counter[str] = field(default_factory=Counter)  # the scripted user's, by reason
    corrected_ticks: Counter[str] = field(default_factory=Counter)  # ticks it held blue, by reason
    unasked_over: Counter[str] = field(default_factory=Counter)  # who drove when it stepped in unasked
    resets: int = 0  # times the scripted user lifted the robot back onto the course

    @property
    def success(self) -> bool:
        """The course was finished without a collision, without ever leaving it and without a reset."""
        return self.finished and self.collisions == 0 and self.max_distance <= OFF_COURSE and not self.resets

    @property
    def max_distance(self) -> float:
        """Farthest the robot was from the centre line [m]."""
        return max((abs(t.distance) for t in self.ticks), default=0.0)

    @property
    def rms_distance(self) -> float:
        """Root mean square distance to the centre line over the lap [m] (paper Table II)."""
        return rms([t.distance for t in self.ticks])

    @property
    def mean_offset(self) -> float:
        """Mean signed distance to the centre line over the lap [m], left positive: a novice that holds
        one side of the line has it far from 0 (NaN for no tick)."""
        return float(np.mean([t.distance for t in self.ticks])) if self.ticks else math.nan

    @property
    def labels(self) -> Counter[str]:
        """Labels the novice took, by who gave them (human, expert:lidar, expert:camera, average)."""
        return Counter(t.label_source for t in self.ticks if t.label_source)

    @property
    def query_ticks(self) -> int:
        """Ticks on which the robot was asking."""
        return sum(t.queried for t in self.ticks)

    @property
    def queries(self) -> int:
        """Times the robot started asking (a run of asking ticks counts once)."""
        return runs_of([t.queried for t in self.ticks])

    @property
    def handoffs(self) -> int:
        """Times control passed to the person: a tick the human drove after one it did not."""
        return runs_of([t.source == "human" for t in self.ticks])

    @property
    def human_ticks(self) -> int:
        """Ticks the person drove (held blue with the stick moved)."""
        return sum(t.source == "human" for t in self.ticks)

    @property
    def human_seconds(self) -> float:
        """Seconds of sim time the person held the gamepad (each tick's command lasts a period)."""
        return self.human_ticks * self.period

    @property
    def human_control_share(self) -> float:
        """The share of the lap's driving time under the person's control (a fraction)."""
        return self.human_ticks / len(self.ticks) if self.ticks else 0.0

    @property
    def period(self) -> float:
        """Sim seconds between ticks (0 with fewer than two)."""
        return self.sim_time / (len(self.ticks) - 1) if len(self.ticks) > 1 else 0.0

    @property
    def held_without_progress(self) -> list[float]:
        """At each tick the person drove: seconds since the robot last got ``PROGRESS_STEP`` further
        along the course while the person held the gamepad (0 on the tick it was taken)."""
        held, best, since = [], -math.inf, -math.inf
        previous = False
        for t in self.ticks:
            human = t.source == "human"
            if human and (not previous or t.progress > best + PROGRESS_STEP):
                best, since = t.progress, t.stamp
            if human:
                held.append(t.stamp - since)
            previous = human
        return held

    @property
    def longest_held_without_progress(self) -> float:
        """The longest stretch the person held the gamepad without progress [s]."""
        return max(self.held_without_progress, default=0.0)

    @property
    def ticks_held_without_progress(self) -> int:
        """Ticks the person drove having held it ``NO_PROGRESS`` seconds or more without progress."""
        return sum(h >= NO_PROGRESS - 1e-9 for h in self.held_without_progress)

    @property
    def sim_time(self) -> float:
        """Simulated seconds the lap took."""
        return self.ticks[-1].stamp - self.ticks[0].stamp if self.ticks else 0.0


def run_lap(
    config: Config,
    strategy: Strategy,
    *,
    teaching: bool,
    gamepad: str | None = None,
    record: Path | None = None,
    progress: Callable[[float, float], None] | None = None,
    max_ticks: int | None = None,
) -> Lap:
    """Drive the course of ``[sim]`` once over the bus; the teacher holds the pad if ``teaching``.

    ``progress(done_m, course_m)`` is called every tick. In an evaluation lap the teach node runs
    ``strategy`` with nobody at the gamepad, so use a strategy that drives the novice alone.
    ``gamepad="hw"`` puts a person with a real gamepad in the teacher's place, in real time.
    """
    from sim.gamepad import TeacherGamepad
    from sim.node import SimNode

    gamepad = gamepad or ("teacher" if teaching else "none")
    config = config.with_overrides({"sim.lockstep": gamepad != "hw", "teach.clock": "sim"})
    lap = Lap(teaching=teaching)
    stop = threading.Event()
    started = time.monotonic()
    sim = SimNode(config, gamepad=gamepad, stop=stop)
    lap.course_length = sim.world.spec.length
    limit = max_ticks or tick_limit(lap.course_length, config)
    with bus.open_session(config) as session:
        truth = TruthByTick(session)
        session.claim("teach")  # in lockstep the simulator waits for a teach node that is alive
        node = TeachNode(session, config, strategy)
        node.on_tick = _keeper(lap, truth, progress, give_up=None if teaching else stop.set)
        recorder = _recorder(session, record)
        thread = sim.start(max_ticks=limit)
        watcher = threading.Thread(target=lambda: (thread.join(), stop.set()), daemon=True)
        watcher.start()
        try:
            node.run(stop)
        finally:
            stop.set()
            thread.join(timeout=10)
            if recorder is not None:
                recorder.wait_written({"decision": node.ticks, "cmd_vel": node.ticks + 1}, timeout=2.0)
                recorder.close()
        lap.stale_ticks = node.stale_ticks
    final = sim.truth
    lap.step_timeouts = sim.timeouts
    if isinstance(sim.gamepad, TeacherGamepad):
        lap.interventions = Counter(sim.gamepad.interventions)
        lap.corrected_ticks = Counter(sim.gamepad.corrected_ticks)
        lap.unasked_over = Counter(sim.gamepad.unasked_over)
        lap.resets = sim.gamepad.resets
    lap.collisions = int(final.collisions)
    lap.finished = bool(final.done)
    lap.wall_time = time.monotonic() - started
    return lap


def tick_limit(length: float, config: Config) -> int:
    """A lap that takes longer than driving the course at a third of the top speed has failed."""
    return int(length / (config["base"]["max_linear"] / 3) * config["teach"]["rate"]) + 100


class TruthByTick:
    """The simulator's ground truths of the last ticks, by stamp: a tick is paired with its own, never
    with whichever came last (the next tick's may be in already, or its own not yet)."""

    KEPT = 32
    WAIT = 2.0  # [s] of wall time for a tick's truth (sent before its clock) to arrive

    def __init__(self, session: bus.Session) -> None:
        self._by_stamp: OrderedDict[int, Any] = OrderedDict()
        self._cond = threading.Condition()
        session.subscribe("ground_truth", self._on_truth)

    def _on_truth(self, msg: Any) -> None:
        with self._cond:
            self._by_stamp[round(msgs.seconds(msg.stamp) * 1e6)] = msg
            while len(self._by_stamp) > self.KEPT:
                self._by_stamp.popitem(last=False)
            self._cond.notify_all()

    def at(self, stamp: float) -> Any | None:
        """The truth stamped ``stamp`` (waited for briefly), else the latest before it; None before any."""
        key = round(stamp * 1e6)
        with self._cond:
            self._cond.wait_for(lambda: any(k >= key for k in self._by_stamp), self.WAIT)
            earlier = [k for k in self._by_stamp if k <= key]
            return self._by_stamp[max(earlier)] if earlier else None


def _keeper(
    lap: Lap,
    truth: TruthByTick,
    progress: Callable[[float, float], None] | None,
    give_up: Callable[[], None] | None = None,
) -> Callable[[Tick], None]:
    """The teach node's per-tick hook: pair the decision with the ground truth of its moment.

    With ``give_up``, a lap that has failed already ends early: at the first collision, when the
    robot left the course, or when it made no progress along it for ``STALL`` seconds of sim time.
    """
    best = [-math.inf, -math.inf]  # progress, and the sim time it was reached
    first: list[float] = []  # wall time of the first tick

    def keep(tick: Tick) -> None:
        now = time.monotonic()
        first[:] = first or [now]
        lap.driving_time = now - first[0]
        gt = truth.at(tick.stamp)
        if gt is None:
            return
        if gt.progress > best[0] + 0.05:
            best[:] = [gt.progress, tick.stamp]
        failed = gt.collisions > 0 or abs(gt.distance) > OFF_COURSE or tick.stamp - best[1] > STALL
        if give_up is not None and failed:
            give_up()
        d = tick.decision
        lap.ticks.append(
            TickRecord(
                stamp=tick.stamp,
                x=gt.x,
                y=gt.y,
                distance=gt.distance,
                progress=gt.progress,
                source=d.source if d else "none",
                queried=bool(d and d.queried),
                label_source=(d.label_source if d and d.labelled else ""),
                novice_unsure=_novice_unsure(d),
            )
        )
        if progress is not None:
            progress(gt.progress, gt.course_length)

    return keep


def rms(values: Sequence[float]) -> float:
    """Root mean square of ``values`` (NaN for none): a lap's distance to the centre line."""
    d = np.asarray(values, dtype=np.float64)
    return float(np.sqrt(np.mean(d * d))) if len(d) else math.nan


def runs_of(flags: Sequence[bool]) -> int:
    """How many runs of True ``flags`` holds (a run that opens the list counts): a lap's queries, a
    policy's mistakes as episodes."""
    return sum(1 for i, f in enumerate(flags) if f and (i == 0 or not flags[i - 1]))


def _recorder(session: bus.Session, path: Path | None) -> Any:
    if path is None:
        return None
    from lira_hw.nodes.recorder import Recorder

    path.parent.mkdir(parents=True, exist_ok=True)
    return Recorder(session, path).start()


def _novice_unsure(decision: Any) -> bool | None:
    """Whether the novice was unsure in ``decision`` (its s at or above theta); None without one."""
    if decision is None or "novice" not in decision.policy_names:
        return None
    return bool(decision.policy_variance[list(decision.policy_names).index("novice")] >= decision.theta)
