"""``lira-hw status`` off a real bus: device presence and rates from a mock driver node, the battery,
who commands the base (a teach node's decisions, a bare cmd_vel publisher, nobody), the claimed
nodes and the bus line."""

from __future__ import annotations

import threading

from conftest import wait_for

from lira_hw import bus, cli, msgs
from lira_hw.commands.status import RobotStatus
from lira_hw.interfaces import Twist
from lira_hw.nodes.driver import DriverNode


def test_status_reads_devices_battery_and_the_commander_off_the_bus(bus_config) -> None:
    with (
        bus.open_session(bus_config) as node_session,
        bus.open_session(bus_config) as teacher,
        bus.open_session(bus_config) as viewer,
        DriverNode(bus_config, "mock", node_session, kinds=("base", "lidar")),
    ):
        status = RobotStatus(viewer, window=2.0)
        assert wait_for(lambda: status.report()["battery"] is not None, 10.0)
        report = status.report()
        assert {k: d["state"] for k, d in report["devices"].items()} == {
            "lidar": "up",
            "camera": "down",
            "gamepad": "down",
            "base": "up",
        }
        assert wait_for(lambda: status.report()["devices"]["lidar"]["rates_hz"].get("scan", 0) > 5, 10.0)
        assert report["battery"]["voltage"] == 12.1
        assert report["commander"]["who"] == "nobody"
        assert report["bus"]["keyed"] is False and report["nodes"] == {}

        cmd = teacher.publisher("cmd_vel")
        assert wait_for(lambda: cmd.matched)
        stop = threading.Event()

        def drive(decisions: bool) -> None:
            decision = teacher.publisher("decision")
            while not stop.wait(0.1):
                cmd.put(msgs.twist_to_msg(Twist(0.1, 0.0)))
                if decisions:
                    decision.put(msgs.decision_msg(0.0, strategy="lira", source="novice", reason=""))

        teacher.claim("teach")
        assert wait_for(lambda: "teach" in status.report()["nodes"], 10.0)
        assert status.report()["commander"]["who"] == "nobody (the teach node is up but silent)"
        for decisions, who in ((False, "an unnamed cmd_vel publisher"), (True, "teach node")):
            stop.clear()
            thread = threading.Thread(target=drive, args=(decisions,), daemon=True)
            thread.start()
            try:
                assert wait_for(lambda who=who: status.report()["commander"]["who"].startswith(who), 10.0)
            finally:
                stop.set()
                thread.join()
        commander = status.report()["commander"]
        assert (commander["strategy"], commander["acting"]) == ("lira", "novice")


def test_the_status_command_prints_one_screen(bus_config, capsys) -> None:
    sets = [
        "--set",
        f"bus.port={bus_config['bus']['port']}",
        "--set",
        f"robot.name={bus_config['robot']['name']}",
    ]
    assert cli.main(["status", "--duration", "0.5", *sets]) == 0
    out = capsys.readouterr().out
    for line in ("battery: no reading", "base commanded by: nobody", "bus: open (no TLS)", "nodes: none"):
        assert line in out
