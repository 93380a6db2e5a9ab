"""The link between a teaching laptop and the robot cut in real time: the base stops, teaching resumes.

The robot is ``lira-hw up --backend mock`` (the driver node of a real robot: the base's own watchdog on
the wall clock, odometry at 20 Hz), the person is the test holding the deadman and pushing the stick.
The robot's processes share one config, as on a robot: the rendezvous port and an explicit endpoint
(``bus.listen``) that the driver node listens on, started first here; the test's session joins it and
watches from the robot's side. The laptop's teach node is a zenoh client of the endpoint
(``bus.connect``) through a TCP link the test cuts and restores, so everything it sends and gets goes
through the link. Stop times are the base's odometry stamps (wall clock) against the moment of the cut.
"""

from __future__ import annotations

import time

from conftest import free_port, wait_for
from link import Link
from test_faults import Seen, Watcher, report
from test_faults_starved import _is_moving, _sets, driving_by_hand

from lira_hw import config as config_mod
from lira_hw import msgs


def _first_stop(watcher: Watcher, after: float) -> Seen | None:
    """The first odometry stamped after ``after`` (wall clock) that shows the base standing."""
    with watcher.lock:
        later = [o for o in watcher.odom if o.stamp > after]
    return next((o for o in later if msgs.msg_to_odometry(o.msg).linear == 0.0), None)


def test_cutting_the_laptop_link_stops_the_base_and_teaching_resumes_when_it_returns(policy_dir):
    """The open connection is reset, and for 3 s every reconnect is refused; then the link comes back."""
    endpoint = free_port()
    robot_sets = _sets(
        bus__port=free_port(), robot__name="linked", bus__listen=f'["tcp/127.0.0.1:{endpoint}"]'
    )
    robot = config_mod.load(None, robot_sets[1::2])  # the test's session: another process on the robot
    link = Link(endpoint)
    laptop_sets = _sets(
        bus__port=free_port(), robot__name="linked", bus__connect=f'["tcp/127.0.0.1:{link.port}"]'
    )
    cmd_timeout, rate = robot["base"]["cmd_timeout"], robot["base"]["rate"]
    try:
        with driving_by_hand(robot, robot_sets, laptop_sets, policy_dir, driver_first=True) as (watcher, _):
            cut = time.time()
            link.cut()
            assert wait_for(lambda: _first_stop(watcher, cut) is not None, 10.0)
            stop = _first_stop(watcher, cut)
            time.sleep(3.0)  # the laptop's reconnects are refused meanwhile
            with watcher.lock:
                moved_while_cut = [o for o in watcher.odom if o.stamp > stop.stamp and _is_moving(o)]
            restored = time.time()
            link.restore()
            assert wait_for(watcher.moving, 30.0), "teaching did not resume when the link came back"
            resumed = time.time() - restored
    finally:
        link.close()
    report(
        "laptop link cut",
        base_stopped_after_cut_s=stop.stamp - cut,
        moving_samples_while_cut=len(moved_while_cut),
        teaching_resumed_after_restore_s=resumed,
        link_connections=link.connections,
    )
    # The first odometry showing the stop: cmd_timeout after the last command the base got (which
    # came before the cut), plus one odometry period and 0.1 s for a loaded machine.
    assert stop.stamp - cut <= cmd_timeout + 1.0 / rate + 0.1
    assert not moved_while_cut
    assert link.connections >= 2  # the laptop came back through the link, not around it
