"""A simulated teaching lap, recorded: the log decodes with mcap_ros2 and rosbags, and replaying it into
a fresh teach node with the same starting policies reproduces the decisions tick by tick."""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path

import pytest

from lira_hw import bus
from lira_hw.learning.policy_set import load_policy_set
from lira_hw.learning.strategy import make_strategy
from lira_hw.logs import Log
from lira_hw.nodes.replayer import Replayer
from lira_hw.nodes.teach import TeachNode
from tools.teaching.laps import run_lap

TICKS = 60


@pytest.fixture(scope="module")
def teaching_log(tmp_path_factory, policy_dir):
    """A short teaching lap with the scripted teacher, recorded to MCAP; (config, log path, lap)."""
    from conftest import free_port

    from lira_hw import config as config_mod

    config = config_mod.load(None, [f"bus.port={free_port()}", "robot.name=replaytest", "sim.length=12"])
    policies = load_policy_set(policy_dir, config)
    strategy = make_strategy("lira", policies.experts, policies.novice, config)
    path = tmp_path_factory.mktemp("logs") / "teach.mcap"
    lap = run_lap(config, strategy, teaching=True, record=path, max_ticks=TICKS)
    return config, path, lap


def test_the_lap_records_every_tick_and_decodes_with_other_readers(teaching_log):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    config, path, lap = teaching_log
    assert len(lap.ticks) >= TICKS - 1
    decisions = [m for m in read_ros2_messages(str(path), topics=["/decision"])]
    assert len(decisions) == len(lap.ticks)
    assert decisions[0].schema.name == "lira_msgs/msg/Decision"
    with AnyReader([Path(path)]) as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
        types = {c.topic: c.msgtype for c in reader.connections}
        scans = [c for c in reader.connections if c.topic == "/scan"]
        conn, _, raw = next(iter(reader.messages(connections=scans)))
        assert len(reader.deserialize(raw, conn.msgtype).ranges) == config["sim"]["lidar_beams"]
    assert types["/scan"] == "sensor_msgs/msg/LaserScan" and types["/odom"] == "nav_msgs/msg/Odometry"
    assert counts["/decision"] == len(lap.ticks)
    assert counts["/cmd_vel"] == len(lap.ticks) + 1  # and the zero twist when the teach node stops
    assert counts["/clock"] >= len(lap.ticks) and counts["/scan"] >= len(lap.ticks)
    assert lap.labels, "the teacher labelled nothing on the lap"


def test_the_same_lap_again_keeps_the_same_ticks_each_with_the_truth_of_its_moment(teaching_log, policy_dir):
    config, _, lap = teaching_log
    policies = load_policy_set(policy_dir, config)
    again = run_lap(config, make_strategy("lira", policies.experts, policies.novice, config), teaching=True,
                    max_ticks=TICKS)  # fmt: skip
    assert again.ticks == lap.ticks  # positions and distances too: never the next tick's truth
    assert again.rms_distance == lap.rms_distance


def test_replaying_the_log_reproduces_the_decisions(teaching_log, policy_dir):
    config, path, _ = teaching_log
    config = config.with_overrides({"teach.clock": "sim"})
    recorded = [msg for _, msg in Log(path).messages(["decision"])]
    policies = load_policy_set(policy_dir, config)
    strategy = make_strategy("lira", policies.experts, policies.novice, config)
    replayed = []
    with bus.open_session(config) as teach_session, bus.open_session(config) as replay_session:
        node = TeachNode(teach_session, config, strategy)
        node.on_tick = lambda tick: replayed.append(tick.decision or tick.reason)
        stop = threading.Event()
        thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
        thread.start()
        replayer = Replayer(replay_session, path, lockstep=True, step_timeout=5.0)
        stats = replayer.run()
        stop.set()
        thread.join(10)
    assert stats.unanswered == 0
    assert len(replayed) == len(recorded)
    assert [d for d in replayed if isinstance(d, str)] == []  # no stale ticks
    for new, old in zip(replayed, recorded, strict=True):
        assert (new.source, new.queried, new.label_source) == (old.source, old.queried, old.label_source)
        assert new.linear == old.linear and new.angular == old.angular
        assert list(new.policy_variance) == list(old.policy_variance)
