"""``lira-hw echo``, ``pub`` and ``topics`` against a real bus (the command runs in-process)."""

from __future__ import annotations

import json
import os
import threading

import numpy as np
import pytest
from conftest import wait_for
from test_msgs_roundtrip import SAMPLES

from lira_hw import bus, cli, msgs
from lira_hw.commands.echo import summarise
from lira_hw.interfaces import Twist


def bus_args(config) -> list[str]:
    return ["--set", f"bus.port={config['bus']['port']}", "--set", f"robot.name={config['robot']['name']}"]


class Repeater:
    """Publishes ``msg`` on ``topic`` every 20 ms from a thread until stopped."""

    def __init__(self, session: bus.Session, topic: str, msg, raw: bytes | None = None) -> None:
        self._publisher = session.publisher(topic)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(msg, raw), daemon=True)
        self._thread.start()

    def _run(self, msg, raw: bytes | None) -> None:
        while not self._stop.wait(0.02):
            if raw is not None:
                self._publisher.put_raw(raw)
            self._publisher.put(msg)

    def __enter__(self) -> Repeater:
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def test_echo_json_prints_ros_field_names(bus_config, capsys) -> None:
    with bus.open_session(bus_config) as session, Repeater(session, "scan", SAMPLES["scan"]):
        assert (
            cli.main(["echo", "scan", "--json", "--count", "2", "--timeout", "10", *bus_args(bus_config)])
            == 0
        )
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2
    scan = json.loads(lines[0])
    assert scan["header"]["frame_id"] == "laser" and len(scan["ranges"]) == 130
    assert scan["ranges"][7] == "inf"
    assert scan["angle_increment"] == pytest.approx(np.radians(1), rel=1e-6)


def test_echo_readable_line_summarises_big_arrays(bus_config, capsys) -> None:
    with bus.open_session(bus_config) as session, Repeater(session, "scan", SAMPLES["scan"], raw=b"junk"):
        assert cli.main(["echo", "scan", "--count", "1", "--timeout", "10", *bus_args(bus_config)]) == 0
    captured = capsys.readouterr()
    line = captured.out.strip()
    assert "ranges=[130 x float32: min" in line and "1 non-finite" in line
    assert "frame_id='laser'" in line and len(line) < 600
    assert "malformed scan" in captured.err


def test_echo_times_out_when_nothing_comes(bus_config, capsys) -> None:
    assert cli.main(["echo", "odom", "--timeout", "0.2", *bus_args(bus_config)]) == 1
    assert "no odom message in 0.2 s" in capsys.readouterr().err


def test_summarise_short_arrays_and_stamps() -> None:
    assert summarise(SAMPLES["joy"]).startswith("{header={stamp=12.500000, frame_id='joy'}, axes=[0, 0.5, -1")
    assert summarise(SAMPLES["decision"]).count("policy_names=['novice', 'lidar', 'camera']") == 1


def test_pub_sends_the_command_then_a_zero_twist(bus_config) -> None:
    with bus.open_session(bus_config) as session:
        got: list = []
        session.subscribe("cmd_vel", lambda m: got.append(msgs.msg_to_twist(m)))
        args = ["pub", "cmd_vel", "--linear", "0.1", "--angular", "-0.4", "--rate", "20", "--duration", "0.3"]
        assert cli.main([*args, *bus_args(bus_config)]) == 0
        assert wait_for(lambda: got and got[-1] == Twist())
    assert got[0] == Twist(0.1, -0.4) and len(got) >= 4
    assert all(t == Twist(0.1, -0.4) for t in got[:-1])


def test_topics_lists_rates_malformed_and_presence(bus_config, capsys) -> None:
    with bus.open_session(bus_config) as session, Repeater(session, "odom", SAMPLES["odom"], raw=b"\x00"):
        session.presence("base")
        session.claim("driver")
        assert cli.main(["topics", "--json", "--duration", "1", *bus_args(bus_config)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["nodes"] == {"driver": [f"pid {os.getpid()} on {os.uname().nodename}"]}
    assert report["bus"]["keyed"] is False and report["bus"]["certificate"] is None
    odom = report["topics"]["odom"]
    assert odom["type"] == "nav_msgs/msg/Odometry"
    assert odom["messages"] > 10 and odom["malformed"] > 10 and 10 < odom["rate_hz"] < 60
    assert report["devices"] == ["base"]
    assert report["down"] == ["camera", "gamepad", "lidar"]  # enabled in the config, no presence
