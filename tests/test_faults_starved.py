"""A starved machine in real time: the base never drives on a stale command.

The robot is ``lira-hw up --backend mock`` (the driver node of a real robot: the base's own watchdog on
the wall clock, odometry at 20 Hz), the person is the test holding the deadman and pushing the stick.
"""

from __future__ import annotations

import contextlib
import itertools
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from conftest import free_port, stop_all, wait_for
from test_driver_node_process import lira_hw
from test_faults import START, Seen, Watcher, report

from lira_hw import bus, msgs
from lira_hw import config as config_mod
from lira_hw.gamepad_profile import get_profile
from lira_hw.interfaces import GamepadState

ROBOT_ONLY_BASE = ["--set", "gamepad.enabled=false"]


def _sets(**values) -> list[str]:
    out = []
    for key, value in values.items():
        out += ["--set", f"{key.replace('__', '.')}={value}"]
    return out


class Person:
    """The test at the gamepad: deadman held, stick forward, 20 Hz, until ``stop()``."""

    def __init__(self, session: bus.Session, profile: str) -> None:
        self._pub = session.publisher("joy")
        self._profile = get_profile(profile)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._hold, daemon=True)
        self._thread.start()

    def _hold(self) -> None:
        while not self._stop.wait(0.05):
            now = time.time()
            axes, buttons = self._profile.encode(GamepadState(now, linear=1.0, deadman=True))
            self._pub.put(msgs.joy_to_msg(now, axes, buttons))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


@contextlib.contextmanager
def driving_by_hand(
    config, robot_sets: list[str], laptop_sets: list[str], policy_dir: Path, *, driver_first: bool = False
) -> Iterator[tuple[Watcher, bus.Session]]:
    """The robot's driver node (mock) and a teach node, the test at the gamepad and watching on the
    bus of ``config``; yields once the teach node drives the base. With ``driver_first`` the driver
    node starts before the test's session, so it holds the robot's rendezvous (and ``bus.listen``)."""
    driver = teach = None
    watcher = Watcher()

    def start_driver() -> subprocess.Popen:
        return lira_hw("up", "--backend", "mock", *ROBOT_ONLY_BASE, *robot_sets, stdout=subprocess.DEVNULL)

    try:
        if driver_first:
            driver = start_driver()
            assert wait_for(lambda: _listening(config["bus"]["port"]) or driver.poll() is not None, START)
        with bus.open_session(config) as session:
            watcher.attach(session)
            person = Person(session, config["gamepad"]["profile"])
            try:
                driver = driver or start_driver()
                assert wait_for(lambda: "base" in session.alive(0.2), START)
                teach = lira_hw(
                    "teach", "--policies", str(policy_dir), *laptop_sets, "--set", "teach.clock=wall",
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                )  # fmt: skip
                assert wait_for(watcher.moving, START), "the teach node never drove the base"
                yield watcher, session
            finally:
                person.stop()
                stop_all(teach, driver)
    finally:
        stop_all(driver)  # one started first that never got to the session


def _listening(port: int) -> bool:
    """Something accepts connections on loopback ``port``."""
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _is_moving(odom: Seen) -> bool:
    return msgs.msg_to_odometry(odom.msg).linear != 0.0


def test_a_starved_machine_never_drives_the_base_on_a_stale_command(policy_dir):
    """A busy loop per core beside the driver node and the teach node for 10 s of driving: every
    odometry sample that shows the base moving has a command from the person decided at most
    ``stale_after`` + ``cmd_timeout`` before it (a decision that took longer than ``stale_after`` is
    sent as zero; the base stops ``cmd_timeout`` after the last command it got)."""
    config = config_mod.load(None, [f"bus.port={free_port()}", "robot.name=starved"])
    sets = _sets(bus__port=config["bus"]["port"], robot__name="starved")
    cmd_timeout, stale_after = config["base"]["cmd_timeout"], config["teach"]["stale_after"]
    hogs: list[subprocess.Popen] = []
    with driving_by_hand(config, sets, sets, policy_dir) as (watcher, _):
        try:
            hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
            started = time.time()
            time.sleep(10.0)
            ended = time.time()
        finally:
            for hog in hogs:
                hog.kill()
                hog.wait()
    with watcher.lock:
        moving = [o.stamp for o in watcher.odom if started <= o.stamp <= ended and _is_moving(o)]
        decided = sorted(d.stamp for d in watcher.decisions if d.msg.source == "human" and d.msg.linear > 0)
    ages = [t - max((s for s in decided if s <= t), default=float("-inf")) for t in moving]
    gaps = [b - a for a, b in itertools.pairwise(decided) if started <= a <= ended]
    report(
        "starved machine (a busy loop per core)",
        odometry_samples_moving=len(moving),
        oldest_command_driven_on_s=max(ages, default=0.0),
        longest_gap_between_decisions_s=max(gaps, default=0.0),
        decisions=len(gaps) + 1,
    )
    assert moving  # it did drive while starved
    assert max(ages) <= stale_after + cmd_timeout + 0.1
