"""``lira-hw up`` wiring: simulator flags become ``sim.*`` keys and reach the simulator; ``--record``
writes the node's topics to MCAP, down to the final zero twist."""

from __future__ import annotations

import json
import signal
import subprocess

import pytest
from conftest import wait_for
from mcap.reader import make_reader
from test_driver_node_process import bus_args, lira_hw

from lira_hw import cli, msgs
from sim.flags import overrides as sim_overrides


def parse(*argv: str):
    return cli.build_parser().parse_args(list(argv))


def test_sim_flags_map_onto_config_keys(bus_config) -> None:
    args = parse("up", "--backend", "sim", "--world", "line", "--seed", "3", "--realtime", "--gui")
    overrides = sim_overrides(args)
    assert overrides == {"sim.world": "line", "sim.seed": 3, "sim.lockstep": False, "sim.gui": True}
    config = bus_config.with_overrides(overrides)
    assert (config["sim"]["world"], config["sim"]["seed"], config["sim"]["lockstep"]) == ("line", 3, False)
    assert sim_overrides(parse("up", "--backend", "sim", "--lockstep")) == {"sim.lockstep": True}
    assert sim_overrides(parse("up", "--backend", "sim")) == {}  # the config file decides
    assert parse("up", "--backend", "sim").gamepad == "teacher"
    with pytest.raises(SystemExit):
        parse("up", "--lockstep", "--realtime")


def test_up_backend_sim_runs_the_configured_world(bus_config) -> None:
    node = lira_hw(
        "up", "--backend", "sim", "--join", "--world", "line", "--seed", "2", "--realtime",
        *bus_args(bus_config),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        echo = lira_hw(
            "echo", "ground_truth", "--json", "--count", "1", "--timeout", "60", *bus_args(bus_config),
            stdout=subprocess.PIPE,
        )  # fmt: skip
        truth = json.loads(echo.communicate(timeout=90)[0])
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=10)
    assert (truth["world"], truth["seed"]) == ("line", 2)


def test_up_record_writes_the_topics_and_the_final_stop(bus_config, tmp_path) -> None:
    path = tmp_path / "run.mcap"
    only_base = [f"--set={k}.enabled=false" for k in ("lidar", "camera", "gamepad")]
    node = lira_hw(
        "up", "--backend", "mock", "--record", str(path), *only_base, *bus_args(bus_config),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    assert wait_for(lambda: path.exists() and path.stat().st_size > 0, timeout=30)
    pub = lira_hw(
        "pub",
        "cmd_vel",
        "--linear",
        "0.1",
        "--duration",
        "1",
        *bus_args(bus_config),
        stdout=subprocess.DEVNULL,
    )
    assert pub.wait(timeout=30) == 0
    node.send_signal(signal.SIGINT)
    _, stderr = node.communicate(timeout=10)
    assert f"recorded {path}" in stderr
    with path.open("rb") as f:
        records = [(c.topic, msgs.decode(m.data, s.name)) for s, c, m in make_reader(f).iter_messages()]
    odoms = [msg for topic, msg in records if topic == "/odom"]
    commands = [msgs.msg_to_twist(msg) for topic, msg in records if topic == "/cmd_vel"]
    assert len(odoms) > 20 and any(t == "/battery" for t, _ in records)
    assert commands[0].linear == 0.1 and commands[-1].is_zero()  # pub's own final zero, recorded too
    assert max(o.twist.twist.linear.x for o in odoms) == pytest.approx(0.1)
    assert odoms[-1].twist.twist.linear.x == 0.0
