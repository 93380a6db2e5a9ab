"""``lira-hw up --backend mock`` as a real process: its messages reach ``lira-hw echo`` in another
process, and Ctrl-C or SIGTERM leaves the base with a zero twist and ends the process promptly."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import commanding, wait_for

from lira_hw import bus

ROOT = Path(__file__).resolve().parents[1]


def bus_args(config) -> list[str]:
    return ["--set", f"bus.port={config['bus']['port']}", "--set", f"robot.name={config['robot']['name']}"]


def lira_hw(*args: str, **kwargs) -> subprocess.Popen:
    """``python -m lira_hw.cli ARGS`` with Ctrl-C enabled even if our parent ignores it."""
    return subprocess.Popen(
        [sys.executable, "-m", "lira_hw.cli", *args],
        cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        text=True,
        **kwargs,
    )


def test_driver_node_messages_are_decoded_by_echo_in_another_process(bus_config) -> None:
    node = lira_hw("up", "--backend", "mock", *bus_args(bus_config), stdout=subprocess.DEVNULL)
    try:
        echoes = {
            topic: lira_hw(
                "echo",
                topic,
                "--json",
                "--count",
                "1",
                "--timeout",
                "30",
                *bus_args(bus_config),
                stdout=subprocess.PIPE,
            )
            for topic in ("scan", "image")
        }
        out = {topic: json.loads(p.communicate(timeout=60)[0]) for topic, p in echoes.items()}
        assert all(p.returncode == 0 for p in echoes.values())
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=10)
    scan, image = out["scan"], out["image"]
    assert scan["header"]["frame_id"] == "laser" and len(scan["ranges"]) == 360
    assert all(1.4 <= r <= 2.6 for r in scan["ranges"])  # the mock's synthetic room
    assert (image["height"], image["width"], image["encoding"]) == (32, 32, "mono8")
    assert len(image["data"]) == 32 * 32


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_the_base_with_a_zero_twist_and_exits(bus_config, sig) -> None:
    """Observed on the real path: the node publishes the base's odometry after the shutdown stop, and
    the mock base's odometry twist is the command it was last given; commands keep coming until the
    process is gone, so the base's own watchdog cannot be what stopped it."""
    only_base = [f"--set={k}.enabled=false" for k in ("lidar", "camera", "gamepad")]
    with bus.open_session(bus_config) as session:
        odoms: list = []
        session.subscribe("odom", odoms.append)
        node = lira_hw(
            "-v", "up", "--backend", "mock", *only_base, *bus_args(bus_config), stderr=subprocess.PIPE
        )
        try:
            with commanding(session, 0.1, 0.5):
                assert wait_for(lambda: odoms and odoms[-1].twist.twist.linear.x == pytest.approx(0.1), 30.0)
                signalled = time.monotonic()
                node.send_signal(sig)
                node.wait(timeout=10)
                exit_time = time.monotonic() - signalled
        finally:
            if node.poll() is None:
                node.kill()
        stderr = node.stderr.read()
    print(f"{sig.name}: exited {exit_time * 1000:.0f} ms after the signal, code {node.returncode}")
    assert node.returncode == 130
    last = odoms[-1].twist.twist
    assert (last.linear.x, last.angular.z) == (0.0, 0.0)
    assert "base stopped: last command Twist(linear=0.0, angular=0.0)" in stderr
    assert exit_time < 5.0  # generous: catches a hang, not a speed claim
