"""A simulation never drives the robot: beside a hardware driver node on the emulated CORE2 firmware,
``lira-hw sim`` runs on a bus of its own and sends the firmware nothing; commands marked as sent on
simulated time are dropped even on a shared bus; a second driver or teach node for one robot refuses."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time

import pytest
from conftest import free_port, wait_for
from test_driver_node_process import lira_hw

from drivers.emulators.rosbot_firmware import RosbotFirmware
from lira_hw import bus, msgs
from lira_hw.cli import main
from lira_hw.errors import BusError
from lira_hw.interfaces import Twist
from lira_hw.nodes.driver import DriverNode
from lira_hw.nodes.teach import TeachNode


def moving(fw: RosbotFirmware) -> list[tuple[float, float, float]]:
    """The cmd_vel frames the firmware got that were not a stop."""
    return [t for t in fw.twists if t[1:] != (0.0, 0.0)]


def test_lira_hw_sim_beside_a_hardware_driver_sends_the_firmware_nothing(policy_dir, tmp_path) -> None:
    # Both processes run with the defaults but for the pty and a bus port and robot name of this test
    # (so parallel tests never meet): the same for both, as two default configs would be.
    shared = ["--set", f"bus.port={free_port()}", "--set", f"robot.name=test{os.getpid()}"]
    sim = ["sim", "--quick", "--laps", "1", "--policies", str(policy_dir), "--no-record", *shared]
    with RosbotFirmware() as fw:
        driver = lira_hw(
            "up", "--backend", "hw", "--set", f"base.port={fw.port}", *shared,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )  # fmt: skip
        try:
            assert wait_for(lambda: fw.configured, 60)  # the driver negotiated the firmware's topics
            beside = tmp_path / "beside.json"
            run = lira_hw(
                *sim, "--out", str(tmp_path / "beside"), "--json", str(beside),
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
            )  # fmt: skip
            _, sim_err = run.communicate(timeout=900)
            assert run.returncode == 0, sim_err
            assert "simulation on a bus of its own" in sim_err
            assert moving(fw) == []  # not one cmd_vel frame of the simulation reached the firmware
            frames = len(fw.twists)
            pub = lira_hw("pub", "cmd_vel", "--linear", "0.1", "--duration", "1", *shared)
            assert pub.wait(timeout=60) == 0
            assert wait_for(lambda: any(t[1:] == (0.1, 0.0) for t in fw.twists))  # the path works
        finally:
            driver.send_signal(signal.SIGINT)
            _, driver_err = driver.communicate(timeout=20)
    print(f"firmware: {frames} cmd_vel frames during the simulation, none of them moving")
    assert driver.returncode == 130, driver_err
    assert "ignoring cmd_vel" not in driver_err  # on a bus of its own, nothing of the sim even arrived
    summary = json.loads(beside.read_text())  # it finished, with its summary, as it does alone
    assert summary["teaching_laps"] == 1 and summary["labels_human"] + summary["labels_expert"] > 0
    print(f"simulation beside the driver: {summary['wall_time_s']} s wall time, success {summary['success']}")


def test_commands_on_simulated_time_are_dropped_on_a_shared_bus(bus_config, policy_dir) -> None:
    """The second guard, for a simulation told to --join: the driver obeys no command marked
    simulated (a sim-clock tick of a teach node, a simulated session) nor an unmarked one."""
    only_base = {f"{kind}.enabled": False for kind in ("lidar", "camera", "gamepad")}
    config = bus_config.with_overrides(only_base)
    with RosbotFirmware() as fw:
        config = config.with_overrides({"base.port": fw.port})
        with bus.open_session(config) as session, DriverNode(config, "hw", session, kinds=("base",)):
            assert wait_for(lambda: fw.configured, 30)
            simulated = bus.isolate(config, join=True)[0]
            pub = lira_hw(
                "pub", "cmd_vel", "--linear", "0.1", "--duration", "2",
                *[a for k in ("bus.port", "robot.name") for a in ("--set", f"{k}={config.get(k)}")],
                "--set", "bus.simulated=true",
            )  # fmt: skip
            with bus.open_session(simulated) as sim_session:
                from lira_hw.learning.policy_set import load_policy_set
                from lira_hw.learning.strategy import make_strategy

                policies = load_policy_set(policy_dir, config)
                strategy = make_strategy("lira", policies.experts, policies.novice, config)
                on_sim_time = config.with_overrides({"teach.clock": "sim"})
                teach = TeachNode(session, on_sim_time, strategy)  # a wall-clock session ...
                for k in range(10):
                    teach.tick(float(k))  # ... ticking on a simulator's clock
                    sim_session.publisher("cmd_vel").put(msgs.twist_to_msg(Twist(0.1, 0.0)))
                    session.zenoh.put(session.key("cmd_vel"), msgs.encode(msgs.twist_to_msg(Twist(0.1, 0))))
                    time.sleep(0.05)
            assert pub.wait(timeout=30) == 0
            assert wait_for(lambda: session.refused["cmd_vel"] >= 30)
            assert moving(fw) == []
            wall = session.publisher("cmd_vel")
            assert wait_for(lambda: wall.put(msgs.twist_to_msg(Twist(0.1, 0.0))) or bool(moving(fw)))


def test_a_second_driver_node_for_one_robot_refuses_naming_the_first(bus_config) -> None:
    args = ["up", "--backend", "mock", "--set", "camera.enabled=false"]
    args += [
        "--set",
        f"bus.port={bus_config['bus']['port']}",
        "--set",
        f"robot.name={bus_config['robot']['name']}",
    ]
    first = lira_hw(*args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        with bus.open_session(bus_config) as session:
            assert wait_for(lambda: "driver" in session.nodes(), 30)
            started = time.monotonic()
            second = lira_hw(*args, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            _, err = second.communicate(timeout=30)
            took = time.monotonic() - started
            assert list(session.nodes()["driver"]) == [f"pid {first.pid} on {os.uname().nodename}"]
    finally:
        first.send_signal(signal.SIGINT)
        first.communicate(timeout=10)
    print(f"second driver node: exit {second.returncode} after {took:.2f} s: {err.strip()}")
    assert (
        second.returncode == 2
        and f"a driver node already runs for robot {bus_config['robot']['name']!r}" in err
    )
    assert f"pid {first.pid}" in err
    # The refusal comes before any device opens; from launch to exit is mostly Python's start-up, which
    # a loaded machine stretches: this bound catches a node that runs on instead of refusing.
    assert took < 30.0


def test_a_second_teach_node_refuses_naming_the_first(bus_config, policy_dir, capsys) -> None:
    argv = ["teach", "--policies", str(policy_dir), "--max-ticks", "1"]
    argv += [
        "--set",
        f"bus.port={bus_config['bus']['port']}",
        "--set",
        f"robot.name={bus_config['robot']['name']}",
    ]
    with bus.open_session(bus_config) as first:
        first.claim("teach")
        assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"a teach node already runs for robot {bus_config['robot']['name']!r}" in err
    assert f"pid {os.getpid()}" in err
    assert main(argv) == 0  # once the first is gone


def test_of_two_claims_at_once_exactly_one_wins(bus_config) -> None:
    sessions = [bus.open_session(bus_config) for _ in range(3)]
    outcomes: list[str] = []

    def claim(session: bus.Session) -> None:
        try:
            session.claim("driver")
            outcomes.append("won")
        except BusError:
            outcomes.append("refused")

    try:
        threads = [threading.Thread(target=claim, args=(s,)) for s in sessions]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        for s in sessions:
            s.close()
    assert sorted(outcomes) == ["refused", "refused", "won"]


@pytest.mark.parametrize("join", [False, True])
def test_isolate_gives_a_simulation_its_own_bus_unless_it_joins(bus_config, join) -> None:
    keyed = bus_config.with_overrides({"bus.connect": ["tcp/192.0.2.1:7447"]})
    config, where = bus.isolate(keyed, join=join)
    assert config["bus"]["simulated"]
    if join:
        assert config["bus"]["port"] == bus_config["bus"]["port"] and "joins" in where
    else:
        assert config["bus"]["port"] != bus_config["bus"]["port"] and config["bus"]["connect"] == []
        assert config["robot"]["name"] != bus_config["robot"]["name"] and "of its own" in where
