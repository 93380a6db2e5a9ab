"""sd_notify from the driver node: READY and watchdog pings over a real datagram socket; a device
thread that hangs stops the pings (so systemd would restart the node), and SIGTERM still stops the base."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
from conftest import commanding, wait_for

from lira_hw import bus
from lira_hw.sdnotify import Notifier

ROOT = Path(__file__).resolve().parents[1]

# The mock lidar's read hangs for good once the file named by LIRA_TEST_HANG exists.
HANGING_NODE = """
import os, sys, threading
from lira_hw import cli
from lira_hw.mock import MockLidar
read = MockLidar._read
def hanging_read(self, timeout):
    if os.path.exists(os.environ["LIRA_TEST_HANG"]):
        threading.Event().wait()
    return read(self, timeout)
MockLidar._read = hanging_read
sys.exit(cli.main(sys.argv[1:]))
"""


class NotifySocket:
    """What systemd listens on: an AF_UNIX datagram socket, abstract (``@name``) or a path."""

    def __init__(self, address: str) -> None:
        self.address = address
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind("\0" + address[1:] if address.startswith("@") else address)
        self.sock.settimeout(0.2)
        self.messages: list[tuple[float, str]] = []

    def receive(self, seconds: float) -> list[str]:
        """Every message that came in ``seconds``."""
        got, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = self.sock.recv(4096).decode()
            except TimeoutError:
                continue
            self.messages.append((time.monotonic(), data))
            got.append(data)
        return got

    def wait_for(self, text: str, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if any(text in m for m in self.receive(0.2)):
                return True
        return False

    def close(self) -> None:
        self.sock.close()


@pytest.mark.parametrize("kind", ["abstract", "path"])
def test_notifier_speaks_to_abstract_and_path_sockets(tmp_path, kind) -> None:
    address = f"@lira-test-{uuid.uuid4().hex}" if kind == "abstract" else str(tmp_path / "notify")
    listener = NotifySocket(address)
    try:
        notifier = Notifier({"NOTIFY_SOCKET": address, "WATCHDOG_USEC": "3000000"})
        assert notifier.enabled and notifier.watchdog_interval == 3.0
        assert notifier.ready("camera up") and notifier.ping()
        assert listener.receive(0.5) == ["READY=1\nSTATUS=camera up", "WATCHDOG=1"]
        notifier.close()
    finally:
        listener.close()


def test_without_systemd_nothing_is_sent() -> None:
    notifier = Notifier({})
    assert not notifier.enabled and not notifier.ready() and not notifier.ping()
    other_pid = Notifier({"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"})
    assert other_pid.watchdog_interval is None  # the pings are another process's job


def test_a_hung_device_thread_stops_the_pings_and_sigterm_still_stops_the_base(bus_config, tmp_path) -> None:
    listener = NotifySocket(f"@lira-test-{uuid.uuid4().hex}")
    hang = tmp_path / "hang"
    settings = [
        f"--set=bus.port={bus_config['bus']['port']}",
        f"--set=robot.name={bus_config['robot']['name']}",
        "--set=camera.enabled=false",
        "--set=gamepad.enabled=false",
    ]
    env = {
        **os.environ,
        "NOTIFY_SOCKET": listener.address,
        "WATCHDOG_USEC": "2000000",  # pings every second; a device is hung after 10 s (two backoffs)
        "LIRA_TEST_HANG": str(hang),
    }
    with bus.open_session(bus_config) as session:
        odoms: list = []
        session.subscribe("odom", odoms.append)
        node = subprocess.Popen(
            [sys.executable, "-c", HANGING_NODE, "-v", "up", "--backend", "mock", *settings],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            with commanding(session, 0.1, 0.0):  # until the node is gone: its own stop must be what stops
                assert listener.wait_for("READY=1", 30.0)
                assert listener.wait_for("WATCHDOG=1", 10.0) and listener.wait_for("WATCHDOG=1", 10.0)
                assert wait_for(lambda: odoms and odoms[-1].twist.twist.linear.x == pytest.approx(0.1), 30.0)
                hang.touch()
                hung_at = time.monotonic()
                assert listener.wait_for("hung: lidar", 40.0)
                after = listener.receive(4.0)  # four ping periods
                assert not any("WATCHDOG=1" in m for m in after), after
                assert odoms[-1].twist.twist.linear.x == pytest.approx(0.1)  # the base is still served
                signalled = time.monotonic()
                node.send_signal(signal.SIGTERM)
                node.wait(timeout=20)
                exit_time = time.monotonic() - signalled
        finally:
            if node.poll() is None:
                node.kill()
            listener.receive(0.5)
            listener.close()
        stderr = node.stderr.read()
    last_ping = max(t for t, m in listener.messages if "WATCHDOG=1" in m)
    print(
        f"last ping {last_ping - hung_at:.1f} s after the lidar hung; exited {exit_time:.2f} s after SIGTERM"
    )
    assert node.returncode == 130
    last = odoms[-1].twist.twist
    assert (last.linear.x, last.angular.z) == (0.0, 0.0)
    assert "base stopped: last command Twist(linear=0.0, angular=0.0)" in stderr
    assert "lidar thread did not finish in time" in stderr
    assert any("STOPPING=1" in m for _, m in listener.messages)
