"""The keyed robot and laptop of docs/robot-install.md section 7 on one machine, as real processes:
many laptop processes at once, every robot-side start order, a killed first process, a restarted
driver node under a running laptop teach node.

The robot's processes share the robot's rendezvous port; the driver node (``lira-hw up``) listens on
the mutual-TLS endpoint as a zenoh router, whoever started first. Every laptop process is a zenoh
client of that endpoint with a teacher's (or observer's, or a stranger's) certificate. The test's own
session joins the robot's rendezvous and watches from the robot's side.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import free_port, stop_all, wait_for
from test_driver_node_process import lira_hw
from test_faults import START, Watcher, report
from test_faults_starved import _listening
from test_keyed_bus import keyed, run

from lira_hw import bus
from lira_hw import config as config_mod
from tools.bench.foxglove_client import FoxgloveClient

NO_PAD = ["--set", "gamepad.enabled=false"]


class Robot:
    """One robot's keyed configs: the robot's own (``robot``), a bare one (rendezvous and name only, as
    a process started without the robot's config), and a laptop's for a certificate (``laptop``)."""

    def __init__(self, keys_dir: Path, name: str) -> None:
        self.keys_dir, self.name = keys_dir, name
        self.port, self.tls = free_port(), free_port()
        self.robot = keyed(self.port, name, keys_dir, "rosbot", listen=f"tls/127.0.0.1:{self.tls}")
        self.bare = ["--set", f"bus.port={self.port}", "--set", f"robot.name={name}"]

    def laptop(self, who: str = "alice", keys_dir: Path | None = None) -> list[str]:
        """A laptop's ``--set`` options as ``who``: its own rendezvous port, the robot's endpoint."""
        return keyed(
            free_port(), self.name, keys_dir or self.keys_dir, who, connect=f"tls/127.0.0.1:{self.tls}"
        )

    def up(self, *extra: str, **kwargs) -> subprocess.Popen:
        """The driver node on the mock backend with the robot's config."""
        kwargs.setdefault("stdout", subprocess.DEVNULL)
        kwargs.setdefault("stderr", subprocess.DEVNULL)
        return lira_hw("up", "--backend", "mock", *NO_PAD, *self.robot, *extra, **kwargs)

    @contextlib.contextmanager
    def watching(self) -> Iterator[tuple[Watcher, bus.Session]]:
        """The test's session on the robot's rendezvous, watching decisions, commands and odometry."""
        watcher = Watcher()
        with bus.open_session(config_mod.load(None, self.bare[1::2])) as session:
            watcher.attach(session)
            yield watcher, session


def reaches(argv: list[str]) -> subprocess.CompletedProcess:
    """A laptop's ``lira-hw echo odom`` of one message: the laptop reaches the driver node."""
    return run("echo", "odom", "--count", "1", "--timeout", "30", *argv)


def lines(path: Path) -> int:
    return len(path.read_text().splitlines()) if path.exists() else 0


def test_a_laptop_runs_teach_view_and_two_echos_at_once_and_each_certificate_gets_its_due(
    pki,
    policy_dir,
    tmp_path,
) -> None:
    r = Robot(pki / "ours", "laptop4")
    alice = r.laptop()
    view_port = free_port()
    robot = r.up()
    procs: list[subprocess.Popen] = [robot]
    try:
        with r.watching() as (watcher, session):
            assert wait_for(lambda: {"base", "lidar", "camera"} <= session.alive(0.2), START)
            out = {name: tmp_path / f"{name}.txt" for name in ("scan", "odom")}
            for topic, path in out.items():
                with path.open("w") as f:
                    procs.append(
                        lira_hw("echo", topic, "--count", "100000", "--timeout", "300", *alice, stdout=f)
                    )
            teach = lira_hw(
                "teach", "--policies", str(policy_dir), *alice, "--set", "teach.clock=wall",
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            view = lira_hw(
                "view", "--port", str(view_port), *alice, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
            procs += [teach, view]
            with FoxgloveClient(f"ws://127.0.0.1:{view_port}", timeout=START) as client:
                assert client.until(lambda: "/scan" in client.channels, START)
                client.subscribe("/scan")
                assert client.until(lambda: len(client.received("/scan")) >= 3, START)  # view receives
            assert wait_for(lambda: len(watcher.taught()) >= 5, START)  # teach decides on the robot's sensors
            assert wait_for(lambda: all(lines(p) >= 5 for p in out.values()), START)  # both echos receive
            assert all(p.poll() is None for p in procs)
            figures = {"echo_" + t: lines(p) for t, p in out.items()} | {"decisions": len(watcher.decisions)}
            stop_all(teach)  # the teacher's pub drives once the teach node has let go of the base

            odom = session.latest("odom")
            pub = lira_hw(
                "pub", "cmd_vel", "--linear", "0.1", "--duration", "60", *alice, stdout=subprocess.DEVNULL
            )
            procs.append(pub)
            assert wait_for(
                lambda: (m := odom.get()) is not None and m[0].twist.twist.linear.x == pytest.approx(0.1), 30
            )
            stop_all(pub)
            observer = run("pub", "cmd_vel", "--linear", "0.1", "--duration", "1", *r.laptop("bob"))
            stranger = run("echo", "scan", *r.laptop(keys_dir=pki / "rogue"))
            assert lines(out["odom"]) > figures["echo_odom"]  # the laptop's echo ran all along
    finally:
        stop_all(*procs)
    report("keyed laptop, four processes at once", **figures)
    print(f"observer: exit {observer.returncode}: {observer.stderr.strip()}")
    print(f"stranger: exit {stranger.returncode}: {stranger.stderr.strip()}")
    assert observer.returncode == 2 and "observer's certificate" in observer.stderr
    assert stranger.returncode == 2 and "not signed by bus.tls_ca" in stranger.stderr


@pytest.mark.parametrize("first", ["record", "up", "teach"])
def test_the_laptop_reaches_the_robot_whoever_started_first_and_after_the_first_is_killed(
    first,
    pki,
    policy_dir,
    tmp_path,
) -> None:
    r = Robot(pki / "ours", f"order{first}")
    starts = {
        "record": lambda: lira_hw(
            "record", "-o", str(tmp_path / "r.mcap"), *r.bare, stdout=subprocess.DEVNULL
        ),
        "teach": lambda: lira_hw(
            "teach",
            "--policies",
            str(policy_dir),
            *r.bare,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        ),
        "up": r.up,
    }
    other = "record" if first == "up" else "up"
    procs: dict[str, subprocess.Popen] = {}
    try:
        procs[first] = starts[first]()  # before the test's session: the first holds the rendezvous
        assert wait_for(lambda: _listening(r.port) or procs[first].poll() is not None, START)
        with r.watching() as (_, session):
            procs[other] = starts[other]()
            assert wait_for(lambda: "base" in session.alive(0.2), START)
            laptop = r.laptop()
            before = reaches(laptop)
            procs[first].send_signal(signal.SIGKILL)
            procs[first].wait(10)
            after = reaches(laptop)
    finally:
        stop_all(*procs.values())
    print(f"{first} first: exit {before.returncode}; after SIGKILL of {first}: exit {after.returncode}")
    print(after.stderr.strip())
    assert before.returncode == 0, before.stderr
    if first == "up":  # the driver node is gone: the laptop is told so at once
        assert (
            after.returncode == 2 and "nothing listens on" in after.stderr and "driver node" in after.stderr
        )
    else:
        assert after.returncode == 0, after.stderr


def test_a_restarted_driver_node_is_rejoined_by_the_laptops_processes_and_the_base_stands_meanwhile(
    pki,
    policy_dir,
    tmp_path,
) -> None:
    """The robot's driver node restarts (SIGTERM and a new one, as ``systemctl restart``) three times
    under a laptop's teach node and echo: each time both receive again with no restart of their own,
    and the base, watched at the firmware, does not move from the old node's end to the new one's."""
    from drivers.emulators.camera_video import write_mjpeg
    from drivers.emulators.rosbot_firmware import RosbotFirmware
    from drivers.emulators.rplidar_device import RPLidarEmulator
    from drivers.emulators.sources import SyntheticRoom

    r = Robot(pki / "ours", "restart")
    alice = r.laptop()
    room = SyntheticRoom()
    motion: list[tuple[float, bool]] = []
    stop = threading.Event()

    def watch_motion() -> None:
        while not stop.wait(0.01):
            motion.append((time.monotonic(), any(room.velocity())))

    echo_out = tmp_path / "echo.txt"
    procs: list[subprocess.Popen] = []
    rejoined, moved_while_down = [], []
    with (
        RosbotFirmware(room) as firmware,
        RPLidarEmulator(room, scan_hz=10.0) as lidar,
        r.watching() as (watcher, session),
    ):
        devices = {
            "base.port": firmware.port,
            "lidar.port": lidar.port,
            "camera.source": write_mjpeg(tmp_path / "c.avi"),
        }
        hw = [a for k, v in devices.items() for a in ("--set", f"{k}={v}")]

        logs: list[Path] = []

        def driver() -> subprocess.Popen:
            logs.append(tmp_path / f"driver-{len(logs)}.log")  # a node that does not come up says why
            with logs[-1].open("w") as err:
                return lira_hw(
                    "up", "--backend", "hw", *NO_PAD, *r.robot, *hw, stdout=subprocess.DEVNULL, stderr=err
                )

        thread = threading.Thread(target=watch_motion, daemon=True)
        thread.start()
        try:
            procs.append(driver())
            assert wait_for(lambda: {"base", "lidar", "camera"} <= session.alive(0.2), START), logs[
                -1
            ].read_text()
            with echo_out.open("w") as f:
                procs.append(
                    lira_hw("echo", "scan", "--count", "100000", "--timeout", "300", *alice, stdout=f)
                )
            procs.append(lira_hw(
                "teach", "--policies", str(policy_dir), *alice, "--set", "teach.clock=wall",
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            ))  # fmt: skip
            assert wait_for(lambda: len(watcher.taught()) >= 5 and any(m for _, m in motion), START)
            for _ in range(3):
                stop_all(procs[0])
                down = time.monotonic()
                seen = (len(watcher.decisions) + 5, lines(echo_out) + 5)
                procs[0] = driver()
                assert wait_for(lambda: "base" in session.alive(0.2), START), logs[-1].read_text()[-4000:]
                base_up = time.monotonic()
                assert wait_for(
                    lambda seen=seen: len(watcher.decisions) > seen[0] and lines(echo_out) > seen[1], START
                )
                rejoined.append(time.monotonic() - down)
                moved_while_down += [t for t, m in motion if down < t < base_up and m]
                assert all(p.poll() is None for p in procs[1:])  # the laptop's processes never restarted
        finally:
            stop.set()
            thread.join()
            stop_all(*procs)
    report("driver node restarted under a laptop", laptop_receives_again_s=[round(t, 2) for t in rejoined])
    assert not moved_while_down
