"""``lira-hw bench view``: the teach node's tick with and without a Foxglove viewer, in one run.

A lockstep sim (``lira-hw up --backend sim``, the scripted teacher at the gamepad, a long course), the
view and a Foxglove client run as processes; the teach node runs here, and every tick is timed (wall
and thread CPU time). The view and the client are spawned once and switched on and off by command.
The run cycles ``--rounds`` times through four phases of ``--ticks`` ticks each: no view; the view
with no client; a client subscribed to every channel and reading all of it; a client subscribed to
every channel that never reads (a stalled viewer). The first ticks after a switch, and ticks stopped
for a stale sensor, are not counted. Lockstep runs as fast as the processes go, so the machine is
fully loaded and the figures show what the view costs the teach node when CPU is short.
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
from lira_hw.bus import free_port
from lira_hw.config import Config

WARM_UP = 20  # decisions before the first phase (torch and the caches warm up)
SETTLE = 20  # decisions after a switch before a phase counts
COURSE = 1000.0  # [m] long enough for every phase of the default run
PHASES = ("no view", "view, no client", "reading viewer", "stalled viewer")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ticks``, ``--rounds``, ``--policies``, ``--world`` (``--json`` comes from ``lira-hw bench``)."""
    parser.add_argument("--ticks", type=int, default=400, help="ticks per phase and round")
    parser.add_argument("--rounds", type=int, default=3, help="times through the four phases")
    parser.add_argument("--policies", metavar="DIR", help="policy set (default: small synthetic experts)")
    parser.add_argument("--world", default="paper-course", help="sim world (default: paper-course)")


def _view_host(config_file: str | None, sets: list[str], port: int, conn: Any) -> None:
    """The view in its own process, started here ("start") and stopped ("stop") on command.

    The process is spawned once, so switching the view on and off costs no interpreter start.
    """
    from lira_hw import config as config_mod
    from lira_hw.nodes.view import View

    config = config_mod.load(config_file, sets)
    while (command := conn.recv()) != "quit":
        if command == "start":
            with bus.open_session(config) as session, View(session, port=port) as view:
                conn.send("serving")
                conn.recv()  # "stop"
                conn.send({"dropped": view.dropped, "malformed": sum(view.malformed.values())})


def _viewer(url: str, conn: Any) -> None:
    """A Foxglove client in its own process: on "read" or "stall" it connects, subscribes to every
    channel and reads all of it (or nothing at all) until "done"; then it says how many frames came."""
    from tools.bench.foxglove_client import FoxgloveClient

    while (command := conn.recv()) != "quit":
        with FoxgloveClient(url) as client:
            client.until(lambda: len(client.channels) > len(bus.TOPICS))
            client.subscribe(*client.channels)
            conn.send("subscribed")
            frames = 0
            while not conn.poll(0.0 if command == "read" else 0.1):
                if command == "read" and client.receive(0.05):
                    frames, client.frames = frames + len(client.frames), []
            conn.recv()  # "done"
            conn.send(frames)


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
        self.elapsed = dict.fromkeys(PHASES, 0.0)  # [s] of wall time in each phase
        tick = node.tick

        def timed(*args: Any, **kwargs: Any) -> Any:
            phase, start, cpu = self.phase, time.perf_counter(), time.thread_time()
            result = tick(*args, **kwargs)
            self.deciding += result.decision is not None
            if phase is not None and phase == self.phase and result.decision is not None:
                self.ticks[phase].append((time.perf_counter() - start, time.thread_time() - cpu))
            return result

        node.tick = timed

    def run_phase(self, phase: str, ticks: int, sim: subprocess.Popen, log: Path) -> None:
        """Let ``SETTLE`` ticks pass, count ``ticks`` more under ``phase``, then none until the next."""
        settled = self.deciding + SETTLE
        while self.deciding < settled:
            _check(sim, log)
            time.sleep(0.01)
        goal = len(self.ticks[phase]) + ticks
        start, self.phase = time.perf_counter(), phase
        while len(self.ticks[phase]) < goal:
            _check(sim, log)
            time.sleep(0.02)
        self.phase = None
        self.elapsed[phase] += time.perf_counter() - start


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the phases and print a table, or one JSON object with ``--json``."""
    from rich.console import Console

    from lira_hw import config as config_mod
    from lira_hw.learning.policy_set import load_policy_set
    from lira_hw.learning.strategy import make_strategy
    from lira_hw.nodes.teach import TeachNode

    console = Console(stderr=True, quiet=args.json)
    port = free_port()
    sets = [*args.set, f"bus.port={free_port()}", f"robot.name=benchview{os.getpid()}"]
    config = config_mod.load(args.config, sets)
    with tempfile.TemporaryDirectory() as tmp:
        policies = Path(args.policies) if args.policies else _policies(config, console, Path(tmp) / "set")
        policy_set = load_policy_set(policies, config)
        strategy = make_strategy("lira", policy_set.experts, policy_set.novice, config)
        load = os.getloadavg()[0]
        stop = threading.Event()
        spawn = multiprocessing.get_context("spawn")
        host, host_end = spawn.Pipe()
        viewer, viewer_end = spawn.Pipe()
        children = [
            spawn.Process(target=_view_host, args=(args.config, sets, port, host_end), daemon=True),
            spawn.Process(target=_viewer, args=(f"ws://127.0.0.1:{port}", viewer_end), daemon=True),
        ]
        for child in children:
            child.start()
        frames = dropped = 0
        with bus.open_session(config) as session:
            node = TeachNode(session, config, strategy)
            timed = _Timed(node)
            teach = threading.Thread(target=node.run, args=(stop,), name="teach", daemon=True)
            teach.start()
            command = ["up", "-v", "--backend", "sim", "--join", "--lockstep", "--world", args.world]
            command += [f"--set=sim.length={COURSE}"]
            log = Path(tmp) / "sim.log"
            sim = _cli(*command, *[f"--set={kv}" for kv in sets], stderr=log)
            try:
                with console.status("warming up: the sim starting, the first decisions"):
                    while timed.deciding < WARM_UP:
                        _check(sim, log)
                        time.sleep(0.1)
                for r in range(args.rounds):
                    console.log(f"round {r + 1}/{args.rounds}")
                    timed.run_phase("no view", args.ticks, sim, log)
                    _ask(host, "start")
                    timed.run_phase("view, no client", args.ticks, sim, log)
                    for phase, how in (("reading viewer", "read"), ("stalled viewer", "stall")):
                        _ask(viewer, how)
                        timed.run_phase(phase, args.ticks, sim, log)
                        got = _ask(viewer, "done")
                        frames += got if how == "read" else 0
                    dropped += _ask(host, "stop")["dropped"]
            finally:
                stop.set()
                teach.join(10)
                _stop(sim)
                for pipe in (host, viewer):
                    pipe.send("quit")
                for child in children:
                    child.join(30)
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
        result[f"{key}_ticks_per_s"] = len(wall) / timed.elapsed[phase]
    result["reading_viewer_frames"] = frames
    result["view_dropped"] = dropped
    result["novice_points_at_end"] = strategy.novice.size
    if args.json:
        print(json.dumps(result))
    else:
        _table(result)
    return 0


def _cli(*argv: str, stderr: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "lira_hw.cli", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL if stderr is None else stderr.open("w"),
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _check(sim: subprocess.Popen, log: Path) -> None:
    """``RuntimeError`` with the end of its log when the sim has exited: no more ticks will come."""
    if sim.poll() is not None:
        tail = log.read_text()[-2000:]
        raise RuntimeError(f"the sim exited with {sim.returncode} before the benchmark ended:\n{tail}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _ask(pipe: Any, command: str, timeout: float = 60.0) -> Any:
    """Send a child process ``command`` and return its answer."""
    pipe.send(command)
    if not pipe.poll(timeout):
        raise RuntimeError(f"no answer to {command!r} within {timeout} s")
    return pipe.recv()


def _table(result: dict[str, Any]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"teach tick vs the Foxglove view ({result['world']}, lockstep, {result['cpus']} CPUs)"
    )
    for column in ("phase", "ticks", "ticks/s", "p50 [ms]", "p99 [ms]", "max [ms]", "CPU p99 [ms]"):
        table.add_column(column, justify="left" if column == "phase" else "right")
    for phase in PHASES:
        key = phase.replace(", ", "_").replace(" ", "_")
        table.add_row(
            phase,
            str(result[f"{key}_ticks"]),
            f"{result[f'{key}_ticks_per_s']:.1f}",
            *(f"{result[f'{key}_tick_{f}_ms']:.2f}" for f in ("p50", "p99", "max", "cpu_p99")),
        )
    Console().print(table)
    print(
        f"load average before: {result['load_average_1min_before']:.2f}; "
        f"the reading viewer got {result['reading_viewer_frames']} frames; "
        f"the view dropped {result['view_dropped']}; "
        f"novice points at the end: {result['novice_points_at_end']}"
    )
