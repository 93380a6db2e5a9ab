"""The teach node on a real bus: it stops on stale sensors, ends human labels the moment the deadman is
released, treats a silent gamepad as no input, and a killed teach node leaves the robot stopped."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from conftest import stop_all, wait_for

from lira_hw import bus, msgs
from lira_hw.gamepad_profile import get_profile
from lira_hw.interfaces import Frame, GamepadState, Scan
from lira_hw.learning.policy_set import load_policy_set
from lira_hw.learning.strategy import make_strategy
from lira_hw.nodes.teach import TeachNode


class Rig:
    """A teach node and a test-side session that plays the robot's sensors and the gamepad."""

    def __init__(self, session, peer, config, policy_dir):
        policies = load_policy_set(policy_dir, config)
        strategy = make_strategy("lira", policies.experts, policies.novice, config)
        self.node = TeachNode(session, config, strategy)
        self.profile = get_profile(config["gamepad"]["profile"])
        self.pubs = {t: peer.publisher(t) for t in ("scan", "image", "joy")}
        self.decisions = peer.latest("decision")
        self.cmd = peer.latest("cmd_vel")
        self.sensor_latest = self.node.sensors
        node_pubs = (self.node._cmd, self.node._decision)  # a put before matching reaches nobody
        assert wait_for(lambda: all(p.matched for p in (*self.pubs.values(), *node_pubs)))

    def sensors(self, t):
        seen = {name: latest.count for name, latest in self.sensor_latest.items()}
        ranges = np.full(130, 2.0, np.float32)
        self.pubs["scan"].put(msgs.scan_to_msg(Scan(t, -math.radians(65), math.radians(1), ranges)))
        image = np.full((32, 32), 200, np.uint8)
        image[:, 14:18] = 20
        self.pubs["image"].put(msgs.frame_to_image(Frame(t, image)))
        assert wait_for(lambda: all(self.sensor_latest[n].count > seen[n] for n in seen))

    def joy(self, t, deadman, linear=0.0):
        axes, buttons = self.profile.encode(GamepadState(t, linear=linear, deadman=deadman))
        count = self.node.joy.count
        self.pubs["joy"].put(msgs.joy_to_msg(t, axes, buttons))
        assert wait_for(lambda: self.node.joy.count > count)


@pytest.fixture
def rig(bus_config, policy_dir):
    config = bus_config.with_overrides({"teach.clock": "wall"})
    with bus.open_session(config) as session, bus.open_session(config) as peer:
        yield Rig(session, peer, config, policy_dir)


def test_missing_sensors_command_zero_and_say_why(rig):
    tick = rig.node.tick(time.time())
    assert tick.decision is None
    assert tick.command.is_zero()
    assert "scan none yet" in tick.reason and "image none yet" in tick.reason
    assert wait_for(lambda: rig.decisions.get() is not None)
    assert "scan none yet" in rig.decisions.get()[0].reason
    assert msgs.msg_to_twist(rig.cmd.wait(2.0)).is_zero()


def test_stale_sensors_stop_the_robot(rig):
    rig.sensors(time.time())
    assert rig.node.tick(time.time()).decision is not None
    time.sleep(rig.node.stale_after + 0.1)
    tick = rig.node.tick(time.time())
    assert tick.decision is None and tick.command.is_zero()
    assert "s old" in tick.reason


def test_releasing_the_deadman_ends_human_labels_at_once(rig):
    now = time.time()
    rig.sensors(now)
    rig.joy(now, deadman=True, linear=0.5)
    held = rig.node.tick(time.time()).decision
    assert held.source == "human" and held.label_source == "human"
    assert held.linear == pytest.approx(0.5 * rig.node.config["base"]["max_linear"], rel=1e-6)
    rig.joy(time.time(), deadman=False, linear=0.5)  # stick still pushed, deadman let go
    released = rig.node.tick(time.time()).decision
    assert released.source != "human" and released.label_source != "human"


def test_a_silent_gamepad_is_no_human_input(rig):
    rig.joy(time.time(), deadman=True, linear=1.0)
    rig.sensors(time.time())
    assert rig.node.tick(time.time()).decision.source == "human"
    time.sleep(rig.node.stale_after + 0.1)  # the pad goes quiet (unplugged, out of range)
    rig.sensors(time.time())
    tick = rig.node.tick(time.time())
    assert tick.decision is not None and tick.decision.source != "human"


def test_ticks_follow_the_sim_clock(bus_config, policy_dir):
    """With a clock on the bus the node decides once per clock tick, at the clock's time."""
    config = bus_config.with_overrides({"teach.clock": "sim"})
    with bus.open_session(config) as session, bus.open_session(config) as peer:
        rig = Rig(session, peer, config, policy_dir)
        clock = peer.publisher("clock")
        stamps = []
        rig.node.on_tick = lambda tick: stamps.append(tick.stamp)
        stop = threading.Event()
        thread = threading.Thread(target=rig.node.run, args=(stop,), daemon=True)
        thread.start()
        assert wait_for(lambda: clock.matched)
        for k in range(5):
            t = 100.0 + 0.2 * k
            rig.sensors(t)
            clock.put(msgs.clock_msg(t))
            assert wait_for(lambda k=k: len(stamps) > k)
        stop.set()
        thread.join(5)
    assert stamps == pytest.approx([100.0, 100.2, 100.4, 100.6, 100.8])


def _cli(*args, config_args):
    return subprocess.Popen(
        [sys.executable, "-m", "lira_hw.cli", *args, *config_args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_killing_the_teach_node_stops_the_robot_within_cmd_timeout(bus_config, policy_dir):
    """Driver node (mock base) and teach node as processes; the teach node dies while driving."""
    sets = [
        "--set",
        f"bus.port={bus_config['bus']['port']}",
        "--set",
        f"robot.name={bus_config['robot']['name']}",
    ]
    driver = _cli("up", "--backend", "mock", config_args=[*sets, "--set", "gamepad.enabled=false"])
    teach = None
    try:
        with bus.open_session(bus_config) as peer:
            odom = peer.latest("odom")
            assert odom.wait(20.0) is not None
            teach = _cli(
                "teach", "--policies", str(policy_dir), config_args=[*sets, "--set", "teach.clock=wall"]
            )
            joy = peer.publisher("joy")
            profile = get_profile(bus_config["gamepad"]["profile"])

            def moving():
                axes, buttons = profile.encode(GamepadState(time.time(), linear=1.0, deadman=True))
                joy.put(msgs.joy_to_msg(time.time(), axes, buttons))
                return msgs.msg_to_odometry(odom.get()[0]).linear > 0.1

            assert wait_for(moving, timeout=60.0), "the teach node never drove the base"
            teach.send_signal(signal.SIGKILL)
            killed = time.time()
            teach.wait(5)
            cmd_timeout = bus_config["base"]["cmd_timeout"]
            assert wait_for(
                lambda: msgs.msg_to_odometry(odom.get()[0]).linear == 0.0, timeout=cmd_timeout + 2.0
            )
            stopped_at = msgs.stamp_of(odom.get()[0])
            # The odometry that first shows the stop is stamped by the driver node; one odom period of slack.
            assert stopped_at - killed < cmd_timeout + 1.0 / bus_config["base"]["rate"] + 0.1
    finally:
        assert not stop_all(teach, driver, timeout=10), "a process did not stop on SIGTERM"
