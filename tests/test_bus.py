"""The bus over a real zenoh session on loopback: every topic, malformed payloads, presence."""

from __future__ import annotations

import threading
import time

import pytest
from conftest import wait_for
from test_msgs_roundtrip import SAMPLES, assert_same

from lira_hw import bus, msgs
from lira_hw.errors import LiraError


@pytest.fixture
def two_sessions(bus_config):
    with bus.open_session(bus_config) as a, bus.open_session(bus_config) as b:
        yield a, b


def test_every_topic_travels_between_sessions(two_sessions) -> None:
    a, b = two_sessions
    latest = {name: b.latest(name) for name in bus.TOPICS}
    publishers = {name: a.publisher(name) for name in bus.TOPICS}
    assert all(wait_for(lambda p=p: p.matched) for p in publishers.values())
    for name, msg in SAMPLES.items():
        publishers[name].put(msg)
    for name, msg in SAMPLES.items():
        got = latest[name].wait(5.0)
        assert got is not None, f"{name} never arrived"
        assert_same(msgs.to_plain(got), msgs.to_plain(msg), name)
        assert b.received[name] == 1
    assert sum(b.malformed.values()) == 0


def test_malformed_payload_is_dropped_and_counted(two_sessions) -> None:
    a, b = two_sessions
    got: list = []
    b.subscribe("cmd_vel", got.append)
    publisher = a.publisher("cmd_vel")
    assert wait_for(lambda: publisher.matched)
    for junk in (b"", b"\x00\x01\x00\x00abc", msgs.encode(SAMPLES["odom"])):
        publisher.put_raw(junk)
    publisher.put(SAMPLES["cmd_vel"])
    assert wait_for(lambda: len(got) == 1)
    assert wait_for(lambda: b.malformed["cmd_vel"] == 3)
    assert b.received["cmd_vel"] == 1
    assert msgs.msg_to_twist(got[0]) == msgs.msg_to_twist(SAMPLES["cmd_vel"])


def test_publisher_refuses_the_wrong_type_and_unknown_topics(two_sessions) -> None:
    a, _ = two_sessions
    with pytest.raises(ValueError, match="geometry_msgs/msg/Twist"):
        a.publisher("cmd_vel").put(SAMPLES["odom"])
    with pytest.raises(LiraError, match="unknown topic 'nope'"):
        a.publisher("nope")


def test_latest_wait_newer_than_and_age(two_sessions) -> None:
    a, b = two_sessions
    latest = b.latest("clock")
    assert latest.get() is None and latest.age() == float("inf")
    publisher = a.publisher("clock")
    assert wait_for(lambda: publisher.matched)
    publisher.put(msgs.clock_msg(1.0))
    assert msgs.stamp_of(latest.wait(5.0)) == pytest.approx(1.0)
    assert latest.wait(0.05, newer_than=1.5) is None  # only the old one so far
    threading.Timer(0.05, publisher.put, args=(msgs.clock_msg(2.0),)).start()
    assert msgs.stamp_of(latest.wait(5.0, newer_than=1.5)) == pytest.approx(2.0)
    assert latest.age() < 5.0


def test_presence_appears_and_withdraws(two_sessions) -> None:
    a, b = two_sessions
    lidar = a.presence("lidar")
    a.presence("camera")
    assert wait_for(lambda: b.alive() == {"lidar", "camera"})
    lidar.withdraw()
    lidar.withdraw()  # idempotent
    assert wait_for(lambda: b.alive() == {"camera"})


def test_robots_do_not_hear_each_other(bus_config) -> None:
    other = bus_config.with_overrides({"robot.name": "other"})
    with bus.open_session(bus_config) as a, bus.open_session(other) as b:
        mine = a.latest("cmd_vel")
        theirs = b.publisher("cmd_vel")
        ours = a.publisher("cmd_vel")
        assert wait_for(lambda: ours.matched)
        theirs.put(SAMPLES["cmd_vel"])
        ours.put(msgs.twist_to_msg(msgs.msg_to_twist(SAMPLES["cmd_vel"])))
        assert mine.wait(5.0) is not None
        time.sleep(0.1)
        assert mine.count == 1 and not theirs.matched


def test_every_topic_drops_garbage_and_still_delivers(two_sessions) -> None:
    a, b = two_sessions
    latest = {name: b.latest(name) for name in bus.TOPICS}
    publishers = {name: a.publisher(name) for name in bus.TOPICS}
    assert all(wait_for(lambda p=p: p.matched) for p in publishers.values())
    junk = (b"\xde\xad\xbe\xef", b"\x00\x01\x00\x00" + b"\xff" * 200, b"\x00\x01\x00\x00" + b"\x00" * 200)
    for name, publisher in publishers.items():  # a topic at a time: no burst of 76 to queue at once
        for _ in range(5):  # a sensor topic drops a sample on a congested link (a loaded machine): again
            for payload in junk:
                publisher.put_raw(payload)
            publisher.put(SAMPLES[name])
            if wait_for(lambda name=name: latest[name].count >= 1, timeout=2.0):
                break
        assert latest[name].count >= 1, name
    assert wait_for(lambda: all(b.malformed[name] >= len(junk) for name in bus.TOPICS))
