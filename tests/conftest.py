"""Shared fixtures: an isolated bus per test (its own loopback port) and headless settings."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import threading

import pytest

from lira_hw import config as config_mod
from lira_hw.timing import wait_until

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")


def wait_for(predicate, timeout: float = 5.0) -> bool:
    """Poll ``predicate()`` every 10 ms until it holds; False after ``timeout`` s."""
    return wait_until(predicate, timeout)


@contextlib.contextmanager
def commanding(session, linear: float, angular: float, period: float = 0.05):
    """Publish ``cmd_vel`` (linear, angular) every ``period`` s from a thread, as a teleop would."""
    from lira_hw import msgs
    from lira_hw.interfaces import Twist

    publisher = session.publisher("cmd_vel")
    stop = threading.Event()

    def command() -> None:
        while not stop.wait(period):
            publisher.put(msgs.twist_to_msg(Twist(linear, angular)))

    thread = threading.Thread(target=command, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


def stop_all(*procs: subprocess.Popen | None, timeout: float = 15.0) -> list[subprocess.Popen]:
    """SIGTERM each process still running (a suite run in the background ignores SIGINT) and wait; one
    still running after ``timeout`` s is killed. Returns the killed ones, for a test that must see
    its processes stop on SIGTERM."""
    running = [p for p in procs if p is not None and p.poll() is None]
    for proc in running:
        proc.send_signal(signal.SIGTERM)
    killed = []
    for proc in running:
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            killed.append(proc)
    return killed


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bus_args(config: config_mod.Config) -> list[str]:
    """The ``--set`` arguments that put a ``lira-hw`` command on ``config``'s private bus."""
    return ["--set", f"bus.port={config['bus']['port']}", "--set", f"robot.name={config['robot']['name']}"]


@pytest.fixture
def bus_config(tmp_path) -> config_mod.Config:
    """The default config on a private rendezvous port and robot name, so parallel tests never cross."""
    return config_mod.load(
        None, [f"bus.port={free_port()}", f"robot.name=test{os.getpid()}", f"record.dir={tmp_path / 'logs'}"]
    )


@pytest.fixture(scope="session")
def pki(tmp_path_factory):
    """A CA with a robot (dialled as 127.0.0.1), a teacher and an observer; a second CA with a teacher."""
    root = tmp_path_factory.mktemp("pki")
    ours, rogue = root / "ours", root / "rogue"
    from lira_hw.cli import main

    for argv in (
        ["keys", "init", "--dir", str(ours)],
        ["keys", "issue", "--dir", str(ours), "rosbot", "--role", "robot", "--host", "127.0.0.1"],
        ["keys", "issue", "--dir", str(ours), "alice", "--role", "teacher"],
        ["keys", "issue", "--dir", str(ours), "bob", "--role", "observer"],
        ["keys", "init", "--dir", str(rogue)],
        ["keys", "issue", "--dir", str(rogue), "alice", "--role", "teacher"],
    ):
        assert main(argv) == 0
    return root


@pytest.fixture(scope="session")
def policy_dir(tmp_path_factory):
    """A small policy set (LiDAR and camera experts cloned from synthetic demonstrations, empty novice).

    Trained once per test session: fitting imports TensorFlow, which takes seconds.
    """
    from lira_hw.learning.synthetic import save_synthetic_set

    return save_synthetic_set(tmp_path_factory.mktemp("policies") / "set", config_mod.defaults())


def pytest_terminal_summary(terminalreporter) -> None:
    """The device contract as a matrix, tests x backends, when tests/test_device_contract.py ran."""
    cells: dict[tuple[str, str], dict[str, str]] = {}
    for outcome in ("passed", "failed", "skipped", "error"):
        for report in terminalreporter.stats.get(outcome, []):
            nodeid = getattr(report, "nodeid", "")
            if "test_device_contract.py::" not in nodeid or "[" not in nodeid:
                continue
            if outcome == "passed" and report.when != "call":
                continue
            name, _, param = nodeid.split("::", 1)[1].partition("[")
            backend, _, kind = param.rstrip("]").partition("-")
            mark = {"passed": "ok", "skipped": "-"}.get(outcome, "FAIL")
            cells.setdefault((name.removeprefix("test_"), kind), {})[backend] = mark
    if not cells:
        return
    backends = ("mock", "sim", "hw", "ros2")  # ros2: the hw base on micro-ROS firmware
    width = max(len(f"{name} [{kind}]") for name, kind in cells)
    terminalreporter.write_sep("-", "device contract: tests x backends (ok, FAIL, - not applicable)")
    terminalreporter.write_line(f"{'':{width}}  " + "  ".join(f"{b:>4}" for b in backends))
    for (name, kind), row in sorted(cells.items()):
        if set(row.values()) == {"-"}:
            continue
        line = "  ".join(f"{row.get(b, '-' if b == 'ros2' else '?'):>4}" for b in backends)  # ros2: a base
        terminalreporter.write_line(f"{f'{name} [{kind}]':{width}}  {line}")
