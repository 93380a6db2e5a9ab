"""``lira-hw bench view``: the teach node's tick with and without a Foxglove viewer, in one run.

A lockstep sim (``lira-hw up --backend sim``, the scripted teacher at the gamepad) and ``lira-hw view``
run as processes; the teach node runs here, and every tick is timed (wall and thread CPU time). The
run cycles ``--rounds`` times through four phases of ``--ticks`` ticks each: no view process; the view
with no client; a client (another process) subscribed to every channel and reading all of it; a
client subscribed to every channel that never reads (a stalled viewer). Ticks while a phase is being
set up, and ticks stopped for a stale sensor, are not counted. Lockstep runs as fast as the processes go, so the machine is fully loaded and
the figures show what the view costs the teach node when CPU is short.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw import bus
from lira_hw.config import Config
from tools.bench_bus import free_port

WARM_UP = 20  # decisions before the first phase (torch and the caches warm up)
PHASES = ("no view", "view, no client", "reading viewer", "stalled viewer")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ticks``, ``--rounds``, ``--policies``, ``--world`` (``--json`` comes from ``lira-hw bench``)."""
    parser.add_argument("--ticks", type=int, default=75, help="ticks per phase and round")
    parser.add_argument("--rounds", type=int, default=4, help="times through the four phases")
    parser.add_argument("--policies", metavar="DIR", help="policy set (default: small synthetic experts)")
    parser.add_argument("--world", default="paper-course", help="sim world (default: paper-course)")


def _client(url: str, read: bool, stop: Any, out: Any) -> None:
    """A viewer in its own process: subscribe to every channel, then read all (or nothing)."""
    from tools.foxglove_client import FoxgloveClient

    with FoxgloveClient(url) as client:
        client.until(lambda: len(client.channels) > len(bus.TOPICS))
        client.subscribe(*client.channels)
        out.put("subscribed")
        frames = 0
        while not stop.is_set():
            if read:
                if client.receive(0.2):
                    frames, client.frames = frames + len(client.frames), []
            else:
                time.sleep(0.1)
        out.put(frames)


def _policies(config: Config, console: Any, where: Path) -> Path:
    """A small policy set from synthetic demonstrations (LiDAR and camera experts, empty novice)."""
    from lira_hw.learning import synthetic
    from lira_hw.learning.policy import make_novice, train_expert
    from lira_hw.learning.policy_set import save_policy_set

    rng = np.random.default_rng(int(config["learning"]["seed"]))
    with console.status("training small synthetic experts"):
        experts = [
            train_expert("lidar", *synthetic.lidar_demos(150, config, rng), config),
            train_expert("camera", *synthetic.camera_demos(150, config, rng), config),
        ]
        save_policy_set(where, experts, make_novice(experts, config), config)
    return where


class _Timed:
    """Wraps a teach node's ``tick``: wall and CPU time of each tick that decided, by phase."""

    def __init__(self, node: Any) -> None:
        self.phase: str | None = None
        self.deciding = 0  # ticks that decided (not stopped for a stale sensor)
        self.ticks: dict[str, list[tuple[float, float]]] = {p: [] for p in PHASES}
        tick = node.tick

        def timed(*args: Any, **kwargs: Any) -> Any:
            phase, start, cpu = self.phase, time.perf_counter(), time.thread_time()
            result = tick(*args, **kwargs)
            self.deciding += result.decision is not None
            if phase is not None and phase == self.phase and result.decision is not None:
                self.ticks[phase].append((time.perf_counter() - start, time.thread_time() - cpu))
            return result

        node.tick = timed

    def run_phase(self, phase: str, ticks: int, stop: threading.Event) -> None:
        """Count ``ticks`` more ticks under ``phase``; then count none until the next phase."""
        goal = len(self.ticks[phase]) + ticks
        self.phase = phase
        while len(self.ticks[phase]) < goal and not stop.is_set():
            time.sleep(0.02)
        self.phase = None


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the phases and print a table, or one JSON object with ``--json``."""
    from rich.console import Console

    from lira_hw.learning.policy_set import load_policy_set
    from lira_hw.learning.strategy import make_strategy
    from lira_hw.nodes.teach import TeachNode

    console = Console(stderr=True, quiet=args.json)
    port = free_port()
    config = config.with_overrides({"bus.port": free_port(), "robot.name": f"benchview{os.getpid()}"})
    bus_args = [
        "--set",
        f"bus.port={config['bus']['port']}",
        "--set",
        f"robot.name={config['robot']['name']}",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        policies = Path(args.policies) if args.policies else _policies(config, console, Path(tmp) / "set")
        policy_set = load_policy_set(policies, config)
        strategy = make_strategy("lira", policy_set.experts, policy_set.novice, config)
        load = os.getloadavg()[0]
        stop = threading.Event()
        procs: dict[str, subprocess.Popen] = {}
        spawn = multiprocessing.get_context("spawn")
        received: dict[str, int] = {}
        with bus.open_session(config) as session:
            node = TeachNode(session, config, strategy)
            timed = _Timed(node)
            teach = threading.Thread(target=node.run, args=(stop,), name="teach", daemon=True)
            teach.start()
            sim = ["up", "--backend", "sim", "--lockstep", "--world", args.world]
            procs["sim"] = _cli(*sim, *bus_args)
            try:
                with console.status("warming up: the sim starting, the first decisions"):
                    while timed.deciding < WARM_UP and teach.is_alive():
                        time.sleep(0.1)
                for r in range(args.rounds):
                    console.log(f"round {r + 1}/{args.rounds}")
                    timed.run_phase("no view", args.ticks, stop)
                    procs["view"] = _cli("view", "--port", str(port), *bus_args)
                    url = f"ws://127.0.0.1:{port}"
                    _wait_port(port, procs["view"])
                    timed.run_phase("view, no client", args.ticks, stop)
                    for phase, read in (("reading viewer", True), ("stalled viewer", False)):
                        quit_, out = spawn.Event(), spawn.Queue()
                        client = spawn.Process(target=_client, args=(url, read, quit_, out), daemon=True)
                        client.start()
                        out.get(timeout=60)  # subscribed to everything
                        timed.run_phase(phase, args.ticks, stop)
                        quit_.set()
                        received[phase] = received.get(phase, 0) + out.get(timeout=60)
                        client.join(30)
                    _stop(procs.pop("view"))
            finally:
                stop.set()
                teach.join(10)
                for proc in procs.values():
                    _stop(proc)
    result: dict[str, Any] = {"world": args.world, "ticks_per_phase": args.ticks * args.rounds}
    result["load_average_1min_before"] = load
    result["cpus"] = os.cpu_count()
    for phase in PHASES:
        wall, cpu = (np.array(v) * 1e3 for v in zip(*timed.ticks[phase], strict=True))
        key = phase.replace(", ", "_").replace(" ", "_")
        result[f"{key}_tick_p50_ms"] = float(np.percentile(wall, 50))
        result[f"{key}_tick_p99_ms"] = float(np.percentile(wall, 99))
        result[f"{key}_tick_max_ms"] = float(wall.max())
        result[f"{key}_tick_cpu_p99_ms"] = float(np.percentile(cpu, 99))
        result[f"{key}_ticks"] = len(wall)
    result["reading_viewer_frames"] = received.get("reading viewer", 0)
    result["novice_points_at_end"] = strategy.novice.size
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0


def _cli(*argv: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "lira_hw.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _wait_port(port: int, proc: subprocess.Popen, timeout: float = 60.0) -> None:
    import socket

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"lira-hw view exited with {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.1)
    raise RuntimeError(f"lira-hw view did not listen on port {port} within {timeout} s")


def _table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"teach tick vs the Foxglove view ({result['world']}, lockstep, {result['cpus']} CPUs)"
    )
    for column in ("phase", "ticks", "p50 [ms]", "p99 [ms]", "max [ms]", "CPU p99 [ms]"):
        table.add_column(column, justify="left" if column == "phase" else "right")
    for phase in PHASES:
        key = phase.replace(", ", "_").replace(" ", "_")
        table.add_row(
            phase,
            str(result[f"{key}_ticks"]),
            *(f"{result[f'{key}_tick_{f}_ms']:.2f}" for f in ("p50", "p99", "max", "cpu_p99")),
        )
    Console().print(table)
    print(
        f"load average before: {result['load_average_1min_before']:.2f}; "
        f"the reading viewer got {result['reading_viewer_frames']} frames; "
        f"novice points at the end: {result['novice_points_at_end']}"
    )
