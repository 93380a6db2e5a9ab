"""``lira-hw bench soak``: the teaching stack run for minutes at full lockstep speed, watched for leaks.

Three processes, as on a robot: a driver node (the simulator in lockstep with the scripted teacher,
driving the course lap after lap), a teach node (``lira-hw teach --save``, so autosave runs too) and a
recorder (``lira-hw record``). Every process's resident memory, open file descriptors and threads are
sampled (psutil) at every lap's end, at a quiet point: the driver opens a new bus session every lap,
and for about 10 s after a session comes or goes every process's zenoh runtime runs two or three
extra threads (tokio's blocking pool, ``acc-N``/``net-N``, ended after 10 s idle), so between laps the
driver waits ``PAUSE`` s, then reports the lap and waits for the sample to be taken. Growth is the last
lap's sample against the first lap's (the issue's figures); ``*_after_warmup`` are the same from the
first lap's end after the first ``WARMUP`` of the run, to tell a warm-up that levels off from a leak
(see ``rss_mb_by_lap``; the processes hand freed heap back to the OS, ``lira_hw.heap``, so a busy
minute's peak does not count as growth: ``peak_rss_mb`` keeps it). The novice's data is
capped (``--novice-points``, full within the first lap), so later growth is a leak, not learning.
Then the MCAP is read back: every tick's clock must have its decision (``lost_decisions``;
``sim_step_timeouts`` counts the ticks the simulator stepped without waiting any longer for one).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lira_hw import bus, heap, msgs
from lira_hw.config import Config
from lira_hw.errors import LiraError
from lira_hw.logs import Log
from tools.bench.soak_watch import (
    Sample,
    after_warmup,
    growth_figures,
    kill_all,
    machine_figures,
    sample,
    stop_process,
)

PROCESSES = ("driver", "teach", "recorder")
PAUSE = 11.0  # [s] between laps: the transient zenoh threads of the last session's end are gone


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``--minutes``, the course, the policies and the novice's cap."""
    parser.add_argument("--minutes", type=float, default=5.0, help="wall time to run (default: 5)")
    parser.add_argument(
        "--length", type=float, default=0.0, help="course length per lap [m] (default: the world's own)"
    )
    parser.add_argument("--world", default="paper-course", help="world of the laps (default: paper-course)")
    parser.add_argument(
        "--policies", metavar="DIR", help="experts to teach with (default: a synthetic set made for the run)"
    )
    parser.add_argument(
        "--novice-points", type=int, default=300, help="cap on the novice's data (learning.max_points)"
    )
    parser.add_argument("--keep", metavar="DIR", help="keep the log and the taught set here")
    parser.add_argument(
        "--backend",
        choices=("sim", "hw"),
        default="sim",
        help="sim: the simulator's laps; hw: the hardware driver node on the wire-level emulators",
    )
    from tools.bench import soak_hw

    soak_hw.add_arguments(parser)


# ---------------------------------------------------------------------------------------------
# The driver process: lap after lap of the simulated course


def drive_laps(config: Config, stop: threading.Event, pause: float = PAUSE) -> None:
    """Run the course of ``[sim]`` again and again in lockstep; one JSON line per lap on stdout.

    A lap's line comes once the next lap's world is built (PyBullet takes 30 MB once, when its second
    world is built) and ``pause`` s have passed; the next lap starts when a line comes on stdin (the
    sample is taken) or stdin closes, so every sample is taken at the same quiet point of the cycle.
    """
    from sim.node import SimNode
    from tools.teaching.laps import tick_limit

    node, lap = SimNode(config, gamepad="teacher", stop=stop), 0
    while True:
        node.run(max_ticks=tick_limit(node.world.spec.length, config))
        lap += 1
        line = {"lap": lap, "ticks": node.ticks, "timeouts": node.timeouts, "done": bool(node.truth.done)}
        if stop.is_set():
            print(json.dumps({**line, "stopped": True}), flush=True)
            return
        node = SimNode(config, gamepad="teacher", stop=stop)
        stop.wait(pause)
        print(json.dumps({**line, "stopped": stop.is_set()}), flush=True)
        if stop.is_set():
            node.close()
            return
        sys.stdin.readline()


def _driver_main() -> None:
    from lira_hw import config as config_mod

    parser = argparse.ArgumentParser(description="the soak benchmark's driver node: laps in lockstep")
    parser.add_argument("--set", action="append", default=[])
    a = parser.parse_args()
    config = config_mod.load(None, a.set).with_overrides({"sim.lockstep": True})
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    heap.trim_every()  # as every lira-hw command does
    drive_laps(config, stop)


# ---------------------------------------------------------------------------------------------
# The benchmark


@dataclass
class Watch:
    """Samples of the three processes at every lap's end, and the laps the driver reported."""

    laps: list[dict[str, Any]] = field(default_factory=list)
    at_lap_end: list[dict[str, Sample]] = field(default_factory=list)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)


def run(args: argparse.Namespace, config: Config) -> int:
    """Run the soak; print a table or one JSON object; 0 when nothing leaked and nothing was lost."""
    from rich.console import Console

    console = Console(stderr=True)
    with tempfile.TemporaryDirectory(prefix="lira-soak-") as tmp:
        out = Path(args.keep) if args.keep else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        policies = (
            Path(args.policies) if args.policies else _synthetic_policies(Path(tmp) / "experts", console)
        )
        if args.backend == "hw":
            from tools.bench import soak_hw

            result = soak_hw.soak(config, args, policies, out, console)
            ok = soak_hw.ok(result)
        else:
            result = soak(config, args, policies, out, console)
            ok = passed(result)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _table(result, console)
    return 0 if ok else 1


def passed(result: dict[str, Any]) -> bool:
    """The sim soak's pass: at most 5 MB of memory growth, no fd growth (not even for one lap after
    the warm-up) or thread growth, no decision lost."""
    return (
        result["rss_growth_mb"] <= 5
        and result["fd_growth"] == 0
        and result["fd_rise_after_warmup"] == 0
        and result["thread_growth"] == 0
        and result["lost_decisions"] == 0
    )


def soak(config: Config, args: argparse.Namespace, policies: Path, out: Path, console: Any) -> dict[str, Any]:
    """Start the three processes, watch them for ``args.minutes``, stop them, read the log back."""
    import psutil
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from tools.bench.record import _free_port

    port, robot = _free_port(), f"soak{os.getpid()}"
    own = {
        "bus.port": port,
        "robot.name": robot,
        "sim.world": args.world,
        "sim.length": args.length,
        "learning.max_points": args.novice_points,
        "teach.clock": "sim",  # as in a lap: between laps the teach node waits for the next clock
    }
    common = [*(["--config", args.config] if args.config else [])]
    for item in [*args.set, *(f"{k}={v}" for k, v in own.items())]:
        common += ["--set", item]
    log_path, taught = out / "soak.mcap", out / "taught"
    watch = Watch()
    procs: dict[str, subprocess.Popen[str]] = {}
    started = time.monotonic()
    load_start = os.getloadavg()
    psutil.cpu_percent()  # starts the machine-wide CPU measurement
    with bus.open_session(config.with_overrides(own)) as hub, contextlib.ExitStack() as cleanup:
        cleanup.callback(kill_all, procs)
        decisions = hub.latest("decision")
        procs["recorder"] = _spawn(["lira_hw.cli", "record", "-o", str(log_path)], common, out)
        procs["teach"] = _spawn(
            ["lira_hw.cli", "teach", "--policies", str(policies), "--save", str(taught)], common, out
        )
        _await_presence(hub, {"recorder": procs["recorder"], "teach": procs["teach"]})
        procs["driver"] = _spawn(
            ["tools.bench.soak"], common, out, stdout=subprocess.PIPE, stdin=subprocess.PIPE
        )
        handles = {name: psutil.Process(p.pid) for name, p in procs.items()}

        def novice_size() -> int | None:
            value = decisions.get()
            return None if value is None else int(value[0].novice_size)

        def on_laps() -> None:
            driver = procs["driver"]
            assert driver.stdout is not None and driver.stdin is not None
            for line in driver.stdout:
                lap = json.loads(line)
                if lap["stopped"]:
                    continue  # cut short by the end of the soak: not a lap
                lap["novice_points"] = novice_size()
                lap["at_s"] = time.monotonic() - started
                watch.laps.append(lap)
                watch.at_lap_end.append({name: sample(h) for name, h in handles.items()})
                with contextlib.suppress(OSError):  # the driver stopped meanwhile
                    driver.stdin.write("sampled\n")
                    driver.stdin.flush()

        reader = threading.Thread(target=on_laps, name="soak-laps", daemon=True)
        reader.start()
        seconds = args.minutes * 60.0
        columns = (TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console) as bar:
            task = bar.add_task("soak", total=seconds)
            while (elapsed := time.monotonic() - started) < seconds:
                for name, h in handles.items():
                    if procs[name].poll() is not None:
                        raise LiraError(f"the {name} process exited early; see {out}/soak-{name}.log")
                    rss = sample(h).rss_mb
                    watch.peak_rss_mb[name] = max(watch.peak_rss_mb.get(name, 0.0), rss)
                last = watch.at_lap_end[-1] if watch.at_lap_end else None
                memory = ", ".join(f"{n} {s.rss_mb:.0f} MB" for n, s in last.items()) if last else "-"
                bar.update(
                    task,
                    completed=elapsed,
                    description=f"soak: {len(watch.laps)} laps, novice {novice_size()}, {memory}",
                )
                time.sleep(1.0)
        for name in PROCESSES:  # the driver first; the teach node's last decisions reach the log
            if name == "driver":
                with contextlib.suppress(OSError):
                    procs[name].stdin.close()  # type: ignore[union-attr]
            stop_process(procs[name])
            if name == "driver":
                reader.join(10)
                time.sleep(1.0)
    wall = time.monotonic() - started
    checked = check_log(log_path)
    return _result(args, watch, checked, wall, load_start, psutil.cpu_percent())


def check_log(path: Path) -> dict[str, Any]:
    """Ticks (distinct clocks, lap by lap) and those without a decision; whether the log is whole."""
    log = Log(path)
    laps: list[tuple[set[float], set[float]]] = []
    latest = float("-inf")
    for m, msg in log.messages(["clock", "decision"]):
        if m.topic == "clock":
            t = round(msgs.seconds(msg.clock), 6)
            if not laps or t < latest:  # the clock starts again: a new lap
                laps.append((set(), set()))
            latest = t
            laps[-1][0].add(t)
        elif laps:
            laps[-1][1].add(round(msgs.seconds(msg.stamp), 6))
    summary = log.summary()
    return {
        "ticks": sum(len(clocks) for clocks, _ in laps),
        "lost_decisions": sum(len(clocks - decided) for clocks, decided in laps),
        "log_laps": len(laps),
        "log_messages": summary.messages,
        "log_mb": round(summary.size / 1e6, 1),
        "log_complete": not summary.truncated,
        "log_malformed": sum(log.malformed.values()),
    }


def _result(
    args: argparse.Namespace,
    watch: Watch,
    checked: dict[str, Any],
    wall: float,
    load_start: tuple[float, ...],
    cpu_percent: float,
) -> dict[str, Any]:
    warm = after_warmup([lap["at_s"] for lap in watch.laps], args.minutes, "laps", "shorten --length")
    return {
        "minutes": args.minutes,
        "laps": len(watch.laps),
        "ticks": checked["ticks"],
        "lost_decisions": checked["lost_decisions"],
        **growth_figures(watch.at_lap_end, warm, PROCESSES),
        "warmup_laps": warm,
        "warmup_s": round(watch.laps[warm]["at_s"], 1),
        "ticks_per_second": round(checked["ticks"] / wall, 1),
        "course_m": args.length,
        "laps_finished": sum(lap["done"] for lap in watch.laps),
        "sim_step_timeouts": sum(lap["timeouts"] for lap in watch.laps),
        "novice_points_after_first_lap": watch.laps[0]["novice_points"],
        "novice_points_at_end": watch.laps[-1]["novice_points"],
        "rss_mb_by_lap": _series(watch, "rss_mb"),
        "threads_by_lap": _series(watch, "threads"),
        "fds_by_lap": _series(watch, "fds"),
        "after_warmup": {name: vars(s) for name, s in watch.at_lap_end[warm].items()},
        "pause_between_laps_s": PAUSE,
        "peak_rss_mb": {name: round(v, 1) for name, v in watch.peak_rss_mb.items()},
        **{k: v for k, v in checked.items() if k not in ("ticks", "lost_decisions")},
        **machine_figures(wall, load_start, cpu_percent),
    }


def _series(watch: Watch, what: str) -> dict[str, list[float]]:
    """``what`` of each process at every lap's end: each lap is a session that left and rejoined."""
    return {name: [round(getattr(s[name], what), 1) for s in watch.at_lap_end] for name in PROCESSES}


def _spawn(
    module_args: list[str], common: list[str], out: Path, stdout: int | None = None, stdin: int | None = None
) -> subprocess.Popen[str]:
    name = "driver" if module_args[0] == "tools.bench.soak" else module_args[1]
    errors = (out / f"soak-{name}.log").open("w")
    try:
        return subprocess.Popen(
            [sys.executable, "-m", *module_args, *common],
            stdin=stdin if stdin is not None else subprocess.DEVNULL,
            stdout=stdout if stdout is not None else subprocess.DEVNULL,
            stderr=errors,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    finally:
        errors.close()  # the child has its own copy


def _await_presence(
    hub: bus.Session, procs: dict[str, subprocess.Popen[str]], timeout: float = 180.0
) -> None:
    deadline = time.monotonic() + timeout
    while not set(procs) <= hub.alive(0.5) | set(hub.nodes(0.5)):  # the recorder's presence, the teach claim
        for name, p in procs.items():
            if p.poll() is not None:
                raise LiraError(f"the {name} process exited with {p.returncode} at start")
        if time.monotonic() > deadline:
            raise LiraError(f"{', '.join(procs)} did not come up within {timeout:.0f} s")
        time.sleep(0.2)


def _table(result: dict[str, Any], console: Any) -> None:
    from rich.table import Table

    table = Table(title=f"soak: {result['minutes']} min")
    table.add_column("figure")
    table.add_column("value", justify="right")
    for key, value in result.items():
        table.add_row(key, json.dumps(value) if isinstance(value, dict | list) else str(value))
    console.print(table)


def _synthetic_policies(path: Path, console: Any) -> Path:
    """Experts cloned from synthetic demonstrations, for a soak without ``--policies``."""
    from lira_hw import config as config_mod
    from lira_hw.learning.synthetic import save_synthetic_set

    console.print("training synthetic experts for the soak (no --policies given)")
    return save_synthetic_set(path, config_mod.defaults())


if __name__ == "__main__":
    _driver_main()
