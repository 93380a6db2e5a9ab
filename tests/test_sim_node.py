"""The sim node over a real zenoh session: lockstep, exact repetition, timeouts, the teacher on the bus."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import defaultdict
from typing import Any

import numpy as np
import pytest
from conftest import wait_for

from lira_hw import bus, msgs
from lira_hw.gamepad_profile import get_profile
from lira_hw.interfaces import Twist
from sim.node import SimNode, run_node
from sim.physics import GroundTruth
from sim.planner import Planner, PlannerParams
from sim.world import world_from_config

TOPICS = ("scan", "image/compressed", "image", "joy", "odom", "ground_truth", "clock")


def truth_of(msg: Any) -> GroundTruth:
    """A ``GroundTruth`` from its message (the clearance is not on the bus)."""
    fields = {f.name for f in dataclasses.fields(GroundTruth)} - {"stamp", "clearance"}
    return GroundTruth(stamp=msgs.seconds(msg.stamp), **{name: getattr(msg, name) for name in fields})


class Controller:
    """Answers every clock with ``policy(t)`` on cmd_vel (and a decision), recording what it sees."""

    def __init__(self, session: bus.Session, policy, *, decide=None, skip: set[int] = frozenset()):
        self.seen: dict[str, list] = defaultdict(list)
        self._cmd = session.publisher("cmd_vel")
        self._decision = session.publisher("decision")
        self._policy, self._decide, self._skip = policy, decide, skip
        self.ready = threading.Event()
        for name in TOPICS:
            session.subscribe(name, lambda msg, name=name: self._on(name, msg))

    def _on(self, name: str, msg: Any) -> None:
        self.seen[name].append(msg)
        if name != "clock" or not self.ready.is_set():
            return
        t = msgs.seconds(msg.clock)
        tick = round(t / 0.2)
        if tick in self._skip:
            return
        self._cmd.put(msgs.twist_to_msg(self._policy(t)))
        if self._decide is not None:
            self._decision.put(self._decide(t))


def run(config, policy, *, decide=None, skip=frozenset(), max_ticks=20, check_presence=False):
    node = SimNode(config, gamepad="teacher")
    with bus.open_session(config) as session:
        ctl = Controller(session, policy, decide=decide, skip=skip)
        thread = node.start(max_ticks=max_ticks)
        if check_presence:
            deadline = time.monotonic() + 10
            while session.alive() != {"base", "lidar", "camera", "gamepad"} and time.monotonic() < deadline:
                time.sleep(0.05)
            assert session.alive() == {"base", "lidar", "camera", "gamepad"}
        ctl.ready.set()
        thread.join(timeout=60)
        assert not thread.is_alive()
        time.sleep(0.1)  # the last tick's messages are still on their way
    return node, ctl.seen


def wavy(t: float) -> Twist:
    return Twist(0.15, math.sin(t))


def query_from_tick_3(t: float) -> Any:
    return msgs.decision_msg(
        t,
        queried=3 <= round(t / 0.2) <= 6,
        policy_names=["novice", "lidar", "camera"],
        policy_linear=[0.0, 0.0, 0.0],
        policy_angular=[0.0, 1.0, -1.0],
    )


@pytest.fixture
def course(bus_config):
    return bus_config.with_overrides({"sim.world": "paper-course", "sim.length": 25.0, "sim.lockstep": True})


def test_lockstep_publishes_every_sensor_then_the_clock_and_steps_on_cmd_vel(course):
    node, seen = run(course, wavy, decide=query_from_tick_3, check_presence=True)
    assert node.ticks == 20 and node.timeouts == 0
    clocks = [msgs.seconds(m.clock) for m in seen["clock"]]
    assert clocks[-21:] == pytest.approx([0.2 * k for k in range(21)], abs=1e-9)
    scan, image = seen["scan"][-1], seen["image"][-1]
    assert len(scan.ranges) == 130 and msgs.stamp_of(scan) == pytest.approx(4.0)
    assert (image.height, image.width, image.encoding) == (32, 32, "mono8")
    # the camera also as a driver sends it, a JPEG (what Foxglove's camera panel shows): each the same
    # picture as the policy's image of its tick, within JPEG's error (~2 grey levels; another view ~70)
    views = {msgs.stamp_of(m): msgs.image_to_frame(m).image.astype(int) for m in seen["image"]}
    shown = [msgs.compressed_to_frame(m) for m in seen["image/compressed"]]
    assert len(shown) == len(seen["image"]) and shown[-1].stamp == pytest.approx(4.0)
    assert all(np.abs(frame.image - views[frame.stamp]).mean() < 4 for frame in shown)
    for name in ("odom", "ground_truth", "joy"):
        assert msgs.stamp_of(seen[name][-1]) == pytest.approx(4.0)
    # the wheels did what cmd_vel said: odometry integrates sin(t) turning at 0.15 m/s
    odom = msgs.msg_to_odometry(seen["odom"][-1])
    assert odom.linear == pytest.approx(0.15) and odom.angular == pytest.approx(math.sin(3.8))
    # the teacher answered the query standing from tick 3 after its reaction time (0.4 s), at tick 5
    profile = get_profile(course["gamepad"]["profile"])
    joy = {
        round(msgs.stamp_of(m) / 0.2): profile.decode(tuple(m.axes), tuple(m.buttons), 0.0)
        for m in seen["joy"]
    }
    assert not joy[4].deadman and joy[5].deadman and joy[5].active


def test_same_seed_repeats_over_the_bus_bit_for_bit_another_seed_differs(course):
    def record(config):
        node, seen = run(config, wavy, decide=query_from_tick_3)
        assert node.timeouts == 0
        tail = lambda name: [msgs.encode(m) for m in seen[name]][-21:]  # noqa: E731
        return {name: tail(name) for name in ("scan", "image", "joy", "odom", "ground_truth")}

    first, second = record(course), record(course)
    assert first == second
    other = record(course.with_overrides({"sim.seed": 1}))
    assert other["scan"] != first["scan"] and other["image"] != first["image"]


def test_without_cmd_vel_it_steps_after_the_timeout_and_the_watchdog_stops_the_base(course):
    config = course.with_overrides({"sim.step_timeout": 0.25, "base.cmd_timeout": 0.5})
    node, seen = run(config, lambda t: Twist(0.2, 0.0), skip=set(range(3, 30)), max_ticks=12)
    assert node.ticks == 12 and node.timeouts == 9
    xs = [truth_of(m).x for m in seen["ground_truth"]][-13:]
    # commands at ticks 0-2 (t = 0.4 s last), stopped once older than 0.5 s: at t = 0.9 s or 0.92 s
    assert 0.2 * 0.9 - 1e-9 <= xs[-1] <= 0.2 * 0.92 + 1e-9
    assert xs[-1] == xs[-4] > xs[2]


def test_a_teach_node_that_is_alive_is_waited_for_however_slow_a_dead_one_is_not(course):
    config = course.with_overrides({"sim.step_timeout": 0.25, "base.cmd_timeout": 0.5})
    node = SimNode(config, gamepad="none")
    with bus.open_session(config) as session:
        teach = session.claim("teach")
        ctl = Controller(session, lambda t: Twist(0.2, 0.0), decide=query_from_tick_3, skip=set(range(3, 30)))
        ctl.ready.set()
        thread = node.start(max_ticks=12)
        # silent from tick 3 on, but alive: the simulator waits, many step timeouts long
        assert wait_for(lambda: node.slow_ticks >= 5, timeout=60)
        assert node.ticks == 3 and node.timeouts == 0
        teach.withdraw()  # the teach node dies: the simulator steps on, the watchdog stops the base
        thread.join(timeout=60)
        assert not thread.is_alive()
        assert wait_for(lambda: len(ctl.seen["ground_truth"]) >= 13)
    assert node.ticks == 12 and node.timeouts == 9
    xs = [truth_of(m).x for m in ctl.seen["ground_truth"]]
    assert xs[-1] == xs[-4] > xs[2]


def test_run_node_reads_the_config_and_ends_when_the_course_is_done(bus_config):
    config = bus_config.with_overrides(
        {"sim.world": "line", "sim.seed": 5, "sim.length": 6.0, "sim.lockstep": True}
    )
    spec = world_from_config(config)
    teacher = Planner(spec, PlannerParams.from_config(config))
    truths: list[GroundTruth] = []
    with bus.open_session(config) as session:
        cmd = session.publisher("cmd_vel")

        def on_clock(msg: Any) -> None:  # the teacher drives from the ground truth published before it
            cmd.put(msgs.twist_to_msg(teacher.desired_action(truths[-1])))

        session.subscribe("ground_truth", lambda msg: truths.append(truth_of(msg)))
        session.subscribe("clock", on_clock)
        assert run_node(config, gamepad="none") == 0
    last = truths[-1]
    assert (last.world, last.seed, last.done, last.collisions) == ("line", 5, True, 0)
    assert last.progress == pytest.approx(6.0, abs=0.3)
    assert max(abs(t.distance) for t in truths) < 0.05


def test_realtime_follows_the_wall_clock_and_applies_the_latest_command(bus_config):
    config = bus_config.with_overrides({"sim.world": "line", "sim.length": 10.0, "sim.lockstep": False})
    with bus.open_session(config) as session:
        cmd = session.publisher("cmd_vel")
        stop = threading.Event()
        node = SimNode(config, gamepad="none", stop=stop)
        thread = node.start(max_ticks=4)
        while thread.is_alive():
            cmd.put(msgs.twist_to_msg(Twist(0.1, 0.0)))
            time.sleep(0.02)
    assert node.ticks == 4 and node.timeouts == 0
    # four periods at 0.1 m/s (the first one may pass before the sessions have met)
    assert node.truth.x == pytest.approx(0.1 * 0.8, abs=0.025)
