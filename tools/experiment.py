"""``lira-hw experiment``: the paper's simulation experiments (Sec. IV-A, Tables I and II, Fig. 6).

1. The two experts are trained by demonstration in their own worlds (LiDAR in the forest, camera on
   the line) once, and kept in ``OUT/experts``; their label counts are Table I.
2. For each strategy (no-expert, averaging, lira) and course seed, a new novice is taught on the
   paper-course by the scripted teacher until it drives the course alone without a collision
   (``tools.sim_teaching.teach``); labels by source are Fig. 6, the RMS distance to the centre line of its
   final lap alone is Table II.
3. Each learned novice then drives course layouts it was never taught on (held-out seeds).

Every finished (strategy, seed) run is kept as JSON in ``OUT/runs``, so an interrupted experiment
resumes where it stopped; runs are spread over worker processes, each with its own bus port.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import faulthandler
import hashlib
import json
import os
import shutil
import signal
import socket
import statistics
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from lira_hw.config import Config
from lira_hw.errors import ExperimentError, LiraError

STRATEGIES = ("no-expert", "averaging", "lira")
QUICK = {"sim.length": 25.0}
SEEDS = 10
QUICK_SEEDS = 2
HELDOUT_BASE = 1000
SENSORS = ("lidar", "camera")
LABEL_SOURCES = ("human", "expert:lidar", "expert:camera", "average")
REASONS = ("asked", "safety", "stall")  # why the scripted user stepped in (sim.gamepad)
# The paper's figures (simulation column), shown beside ours.
PAPER_TABLE1 = {"lidar": 350, "camera": 455}
PAPER_TABLE2 = {"no-expert": (0.23, 0.29, 0.33), "averaging": (0.22, 0.28, 0.43), "lira": (0.18, 0.23, 0.28)}
PAPER_NAMES = {"no-expert": "No Expert", "averaging": "Expert Averaging", "lira": "LIRA"}
EXPERT_NAMES = {"lidar": "LidExpert", "camera": "CamExpert"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw experiment``."""
    parser.add_argument("--out", metavar="DIR", default="runs/experiment", help="where results go")
    parser.add_argument(
        "--seeds", type=int, help=f"course seeds per strategy (default {SEEDS}; --quick {QUICK_SEEDS})"
    )
    parser.add_argument(
        "--quick", action="store_true", help=f"the 25 m course and {QUICK_SEEDS} seeds, for a first look"
    )
    parser.add_argument(
        "--strategies", nargs="+", choices=STRATEGIES, default=list(STRATEGIES), help="strategies to compare"
    )
    parser.add_argument("--heldout", type=int, default=2, help="held-out course seeds per learned policy")
    parser.add_argument("--laps", type=int, default=8, help="teaching laps per run at most (default 8)")
    parser.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="worker processes (1: in this one)"
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="spread the runs over the Dask distributed cluster at ADDRESS (extra 'dask'; its workers "
        "need lira-hw installed and OUT on a file system they share)",
    )
    parser.add_argument("--retrain", action="store_true", help="train the experts even if some are stored")
    parser.add_argument("--record", action="store_true", help="write an MCAP log of every lap")


@dataclass(frozen=True)
class Job:
    """One (strategy, seed) run, as plain data so that it crosses to a spawned worker."""

    strategy: str
    seed: int
    sections: dict[str, dict[str, Any]]
    out: str
    laps: int
    heldout: tuple[int, ...]
    record: bool
    key: str

    @property
    def path(self) -> Path:
        """Where the finished run is kept."""
        return Path(self.out) / "runs" / f"{self.strategy}-seed{self.seed}.json"


def settings_key(config: Config, **extra: Any) -> str:
    """A digest of everything that shapes a result, so a run kept from other settings is not reused."""
    sections = {s: dict(v) for s, v in config.items() if s not in ("bus", "robot", "record")}
    text = json.dumps({"config": sections, **extra}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _private_bus(config: Config) -> Config:
    """The config on a loopback port of its own, so parallel workers' buses never cross."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return config.with_overrides({"bus.port": port, "robot.name": f"experiment{os.getpid()}p{port}"})


def _in_worker(what: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, with a project error turned into one that crosses back from a worker process."""
    try:
        return fn(*args)
    except LiraError as exc:
        raise ExperimentError(f"{what}: {exc}") from None


def run_job(job: Job) -> dict[str, Any]:
    """Teach a novice with one strategy on one seed, evaluate it on held-out seeds, keep it as JSON."""
    return _in_worker(f"{job.strategy} seed {job.seed}", _run_job, job)


def _run_job(job: Job) -> dict[str, Any]:
    """Teach (unless a kept run has the teaching part), then drive the held-out seeds not yet driven.

    The teaching result is kept before the held-out laps, and after each of them, so an interrupted
    run redoes only what is missing; held-out laps reload the learned novice from its policy set.
    """
    from lira_hw.learning.policy_set import load_policy_set
    from lira_hw.learning.strategy import NoviceAlone
    from tools.laps import run_lap

    config = _private_bus(Config(job.sections)).with_overrides({"sim.seed": job.seed})
    run_dir = Path(job.out) / "runs" / f"{job.strategy}-seed{job.seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    with open(run_dir / "progress.log", "a") as log:
        faulthandler.register(signal.SIGUSR1, file=log, all_threads=True)  # kill -USR1: where it hangs
        try:
            result = _kept(job, partial=True) or _teach_run(job, config, run_dir, log)
            driven = {h["seed"]: h for h in result["heldout"]}
            policies = load_policy_set(run_dir / "policies", config)
            for seed in job.heldout:
                if seed in driven:
                    continue
                print(f"held-out seed {seed}: novice alone", file=log, flush=True)
                lap = run_lap(
                    config.with_overrides({"sim.seed": seed}),
                    NoviceAlone(policies.experts, policies.novice, config),
                    teaching=False,
                )
                driven[seed] = _lap_result(lap, seed)
                result["heldout"] = list(driven.values())
                _write_json(job.path, result)
                print(f"held-out seed {seed}: {driven[seed]}", file=log, flush=True)
        finally:
            faulthandler.unregister(signal.SIGUSR1)
    return result | {"heldout": [driven[s] for s in job.heldout]}


def _teach_run(job: Job, config: Config, run_dir: Path, log: Any) -> dict[str, Any]:
    """The teaching part of a run: taught until the novice drives alone; kept, with the novice."""
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set
    from tools.sim_teaching import TeachingRecord, teach

    started = time.monotonic()
    experts = load_policy_set(Path(job.out) / "experts", config).experts
    laps, strategy = teach(
        config,
        experts,
        job.strategy,
        run_dir,
        laps=job.laps,
        record=job.record,
        console=Console(file=log, width=100),
    )
    save_policy_set(run_dir / "policies", experts, strategy.novice, config)
    summary = TeachingRecord(laps=laps).summary(job.strategy)
    final = next(lap for lap in reversed(laps) if not lap.teaching)
    result = {
        "key": job.key,
        "strategy": job.strategy,
        "seed": job.seed,
        **{k: v for k, v in summary.items() if k not in ("strategy", "files", "expert_labels_table1")},
        "novice_points": int(strategy.novice.size),
        "heldout": [],
        "final_lap": lap_to_json(final),
        "wall_time_s": round(time.monotonic() - started, 1),
    }
    _write_json(job.path, result)
    return result


def _lap_result(lap: Any, seed: int) -> dict[str, Any]:
    return {
        "seed": seed,
        "success": lap.success,
        "finished": lap.finished,
        "collisions": lap.collisions,
        "rms_distance_m": lap.rms_distance,
        "max_distance_m": lap.max_distance,
        "sim_time_s": round(lap.sim_time, 1),
        "wall_time_s": round(lap.wall_time, 2),
        "driving_time_s": round(lap.driving_time, 2),
        "step_timeouts": lap.step_timeouts,
        "lap": lap_to_json(lap),
    }


def lap_to_json(lap: Any) -> dict[str, Any]:
    """A lap with its ticks, compactly, so the trajectory plot can be drawn from a kept run."""
    fields = ("stamp", "x", "y", "distance", "progress", "source", "queried", "label_source")
    return {
        "teaching": lap.teaching,
        "collisions": lap.collisions,
        "finished": lap.finished,
        "course_length": lap.course_length,
        "wall_time": lap.wall_time,
        "resets": lap.resets,
        "fields": list(fields),
        "ticks": [[getattr(t, f) for f in fields] for t in lap.ticks],
    }


def lap_from_json(data: Mapping[str, Any]) -> Any:
    """The ``tools.laps.Lap`` that ``lap_to_json`` kept."""
    from tools.laps import Lap, TickRecord

    fields = data["fields"]
    return Lap(
        teaching=data["teaching"],
        ticks=[TickRecord(**dict(zip(fields, row, strict=True))) for row in data["ticks"]],
        collisions=data["collisions"],
        finished=data["finished"],
        course_length=data["course_length"],
        wall_time=data["wall_time"],
        resets=data.get("resets", 0),
    )


def _write_json(path: Path, data: Any) -> None:
    """Write atomically: a crash leaves the old file or the new one, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=1, allow_nan=True) + "\n")
    os.replace(tmp, path)


def _kept(job: Job, *, partial: bool = False) -> dict[str, Any] | None:
    """The run kept for ``job`` under the same settings: complete (every held-out seed driven), or
    with ``partial`` at least its teaching part; else None."""
    try:
        data = json.loads(job.path.read_text())
    except (OSError, ValueError):
        return None
    if data.get("key") != job.key or not (Path(job.out) / "runs" / job.path.stem / "policies").is_dir():
        return None
    if partial:
        return data
    driven = {h["seed"]: h for h in data["heldout"]}
    if not all(s in driven for s in job.heldout):
        return None
    return data | {"heldout": [driven[s] for s in job.heldout]}


def kept_result(job: Job) -> dict[str, Any] | None:
    """The finished run kept for ``job`` (taught and driven on all its held-out seeds), or None."""
    return _kept(job)


def _train_expert_job(sensor: str, sections: dict[str, dict[str, Any]], where: str) -> Any:
    """Train one expert by demonstration into a policy set of its own (a worker's part of Table I)."""
    from tools.expert_training import train_and_store

    return _in_worker(f"{sensor} expert", train_and_store, sensor, Config(sections), Path(where))


def experts_ready(
    config: Config, out: Path, *, retrain: bool, pool: Executor | None, say: Callable[[str], None]
) -> list[dict[str, Any]]:
    """Both experts in ``OUT/experts`` (trained now if missing or from other settings); Table I rows."""
    from lira_hw.learning.policy import make_novice
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set

    where, meta = out / "experts", out / "experts.json"
    key = settings_key(config)
    try:
        kept = json.loads(meta.read_text())
    except (OSError, ValueError):
        kept = {}
    if not retrain and kept.get("key") == key and (where / "manifest.json").exists():
        say(f"experts loaded from {where} (trained earlier with these settings)")
        return kept["reports"]
    say("training the experts by demonstration: LiDAR in the forest, camera on the line")
    sections = {s: dict(v) for s, v in config.items()}
    parts = {s: out / "experts.parts" / s for s in SENSORS}
    if pool is not None:
        futures = {s: pool.submit(_train_expert_job, s, sections, str(parts[s])) for s in SENSORS}
        reports = {s: f.result() for s, f in futures.items()}
    else:
        reports = {s: _train_expert_job(s, sections, str(parts[s])) for s in SENSORS}
    experts = [load_policy_set(parts[s], config).experts[0] for s in SENSORS]
    experts.sort(key=lambda e: e.name)
    save_policy_set(where, experts, make_novice(experts, config), config)
    shutil.rmtree(out / "experts.parts", ignore_errors=True)
    rows = [asdict(reports[s]) | {"total_labels": reports[s].total_labels} for s in SENSORS]
    _write_json(meta, {"key": key, "reports": rows})
    for r in rows:
        say(f"{r['sensor']} expert: {r['total_labels']} labels in {len(r['labels'])} rounds")
    return rows


def run(args: argparse.Namespace, config: Config) -> int:
    """The whole experiment (resuming kept runs); 0 once its results are written, whatever they show."""
    console = Console()
    started = time.monotonic()
    config = config.with_overrides({"sim.world": "paper-course", **(QUICK if args.quick else {})})
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else SEEDS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    heldout = tuple(HELDOUT_BASE + i for i in range(args.heldout))
    workers = max(1, args.workers)
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{workers} worker(s)"
    with executor(args.scheduler, workers) as pool:
        console.rule("experts (Table I)")
        with console.status("experts: loading, or training both by demonstration (minutes)"):
            experts = experts_ready(config, out, retrain=args.retrain, pool=pool, say=console.print)
        console.print(f"experts ready after {time.monotonic() - started:.0f} s")
        key = settings_key(config, laps=args.laps, experts=_experts_key(out))
        sections = {s: dict(v) for s, v in config.items()}
        jobs = [
            Job(s, seed, sections, str(out), args.laps, heldout, args.record, key)
            for seed in range(seeds)
            for s in args.strategies
        ]
        results: dict[tuple[str, int], dict[str, Any]] = {}
        for job in jobs:
            kept = kept_result(job)
            if kept is not None:
                results[(job.strategy, job.seed)] = kept
        todo = [j for j in jobs if (j.strategy, j.seed) not in results]
        length = config["sim"]["length"] or "120"
        console.rule(f"teaching: {len(jobs)} runs on the {length} m paper-course, {where}")
        console.print(f"reused {len(results)} kept runs, computing {len(todo)}")
        stage = time.monotonic()
        _run_jobs(todo, pool, results, console)
        if todo:
            busy = sum(results[(j.strategy, j.seed)]["wall_time_s"] for j in todo)
            console.print(
                f"teaching stage: {time.monotonic() - stage:.0f} s wall for {busy:.0f} s of runs on {where}"
            )
    runs = [results[(j.strategy, j.seed)] for j in jobs]
    files = write_results(out, config, experts, runs, args.strategies)
    print_tables(console, experts, by_strategy(runs, args.strategies))
    wall = time.monotonic() - started
    console.print(f"computed {len(todo)} runs, reused {len(jobs) - len(todo)}; wall time {wall:.0f} s")
    for name, path in files.items():
        console.print(f"{name}: {path}")
    return 0


def _experts_key(out: Path) -> str:
    """The kept experts' own key: new experts make every kept run stale."""
    try:
        return json.loads((out / "experts.json").read_text())["key"] + str(
            (out / "experts" / "manifest.json").stat().st_mtime_ns
        )
    except (OSError, ValueError, KeyError):
        return ""


@contextlib.contextmanager
def executor(scheduler: str | None, workers: int) -> Iterator[Executor | None]:
    """Where the runs go: the Dask distributed cluster at ``scheduler``, else ``workers`` local worker
    processes (spawned, each with a bus of its own), or None for this process alone."""
    if scheduler:
        try:
            from distributed import Client
        except ImportError:
            raise LiraError("--scheduler needs Dask: pip install 'lira-hw[dask]'") from None
        try:
            client = Client(scheduler, timeout=10)
        except OSError as exc:
            raise LiraError(f"no Dask scheduler at {scheduler}: {exc}") from None
        with client:
            yield client.get_executor(pure=False)  # the same job twice is two runs, never one
    elif workers > 1:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            yield pool
    else:
        yield None


def _run_jobs(
    todo: Sequence[Job],
    pool: Executor | None,
    results: dict[tuple[str, int], dict[str, Any]],
    console: Console,
) -> None:
    """Run the jobs (in the pool if there is one), with a progress bar and a line per finished run."""
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
        task = bar.add_task("runs", total=len(todo))

        def done(result: dict[str, Any]) -> None:
            results[(result["strategy"], result["seed"])] = result
            bar.advance(task)
            console.print(_one_line(result))

        if pool is None:
            for job in todo:
                bar.update(task, description=f"{job.strategy} seed {job.seed}")
                done(run_job(job))
        else:
            futures = [pool.submit(run_job, job) for job in todo]
            for future in as_completed(futures):
                done(future.result())


def _one_line(r: Mapping[str, Any]) -> str:
    ok = "[green]drove alone[/]" if r["success"] else "[red]did not drive alone[/]"
    return (
        f"{r['strategy']} seed {r['seed']}: {ok} after {r['teaching_laps']} teaching lap(s), "
        f"{r['labels_human']} human / {r['labels_expert']} expert labels, RMS {r['rms_distance_m']:.3f} m, "
        f"held-out {sum(h['success'] for h in r['heldout'])}/{len(r['heldout'])}, {r['wall_time_s']:.0f} s"
    )


# ---------------------------------------------------------------------------------------------------
# Results: tables, CSV, plots


def _stats(values: Iterable[float]) -> tuple[float, float, float] | None:
    v = [x for x in values if x is not None and x == x]
    return (min(v), statistics.fmean(v), max(v)) if v else None


def _fmt3(t: tuple[float, ...] | None, digits: int = 2) -> str:
    return " / ".join(f"{x:.{digits}f}" for x in t) if t else "n/a"


def table1(experts: Sequence[Mapping[str, Any]]) -> list[list[str]]:
    """Rows of Table I: labels each expert took to drive its world alone, beside the paper's."""
    return [
        [
            EXPERT_NAMES.get(r["sensor"], r["sensor"]),
            r["world"],
            str(r["total_labels"]),
            str(PAPER_TABLE1.get(r["sensor"], "")),
            "yes" if r["success"] else "no",
        ]
        for r in experts
    ]


def by_strategy(runs: Sequence[Mapping[str, Any]], strategies: Sequence[str]) -> dict[str, list[Mapping]]:
    """The runs grouped by strategy, seeds in order."""
    return {s: sorted((r for r in runs if r["strategy"] == s), key=lambda r: r["seed"]) for s in strategies}


def table2(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows of Table II: RMS distance of each learned policy's final lap alone, min/mean/max over seeds."""
    rows = []
    for s, runs in groups.items():
        ok = sum(r["success"] for r in runs)
        rows.append(
            [
                PAPER_NAMES.get(s, s),
                _fmt3(_stats(r["rms_distance_m"] for r in runs if r["success"]), 3),
                _fmt3(PAPER_TABLE2.get(s)),
                f"{ok}/{len(runs)}",
                _fmt3(_stats(r["rms_distance_m"] for r in runs), 3),
                f"{max(lap_from_json(r['final_lap']).max_distance for r in runs):.2f}" if runs else "n/a",
            ]
        )
    return rows


def fig6(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows of the Fig. 6 figures: human and expert labels per strategy, min/mean/max over seeds."""
    rows = []
    for s, runs in groups.items():
        rows.append(
            [
                PAPER_NAMES.get(s, s),
                ", ".join(str(r["labels_human"]) for r in runs),
                _fmt3(_stats(r["labels_human"] for r in runs), 1),
                _fmt3(_stats(r["labels_expert"] for r in runs), 1),
                _fmt3(_stats(r["queries"] for r in runs), 1),
                _fmt3(_stats(r["teaching_laps"] for r in runs), 1),
            ]
        )
    return rows


def heldout_table(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows of the held-out evaluation: every learned policy on course seeds it was never taught on."""
    rows = []
    for s, runs in groups.items():
        laps = [h for r in runs for h in r["heldout"]]
        rows.append(
            [
                PAPER_NAMES.get(s, s),
                f"{sum(h['success'] for h in laps)}/{len(laps)}",
                f"{sum(h['finished'] for h in laps)}/{len(laps)}",
                str(sum(h["collisions"] for h in laps)),
                _fmt3(_stats(h["rms_distance_m"] for h in laps), 3),
            ]
        )
    return rows


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


T1_HEADER = ("Expert", "trained in", "labels (ours)", "labels (paper, sim)", "drives its world alone")
T2_HEADER = (
    "Distance to the centre [m]",
    "ours min / mean / max (runs that drove alone)",
    "paper min / mean / max",
    "drove alone",
    "all runs min / mean / max (an unfinished lap is RMS over the part driven)",
    "farthest off the line [m]",
)
F6_HEADER = (
    "Strategy",
    "human labels per seed",
    "human min / mean / max",
    "expert labels min / mean / max",
    "queries min / mean / max",
    "teaching laps min / mean / max",
)
HO_HEADER = ("Strategy", "success", "finished", "collisions", "RMS min / mean / max [m]")


def write_results(
    out: Path,
    config: Config,
    experts: Sequence[Mapping[str, Any]],
    runs: Sequence[Mapping[str, Any]],
    strategies: Sequence[str],
) -> dict[str, Path]:
    """results.md, results.csv, the Fig. 6 box plot, the offset and the trajectory plots; their paths."""
    from sim.world import world_from_config
    from tools.laps import OFF_COURSE
    from tools.plots import plot_label_boxes, plot_laps, plot_offsets

    groups = by_strategy(runs, strategies)
    files = {
        "results_md": out / "results.md",
        "results_csv": out / "results.csv",
        "human_labels_png": out / "human_labels.png",
        "offsets_png": out / "offsets.png",
        "trajectories_png": out / "trajectories.png",
    }
    plot_label_boxes(
        {PAPER_NAMES.get(s, s): [r["labels_human"] for r in g] for s, g in groups.items()},
        files["human_labels_png"],
    )
    first = min(r["seed"] for r in runs) if runs else 0
    shown = {
        PAPER_NAMES.get(s, s): lap_from_json(r["final_lap"])
        for s, g in groups.items()
        for r in g
        if r["seed"] == first
    }
    if shown:
        spec = world_from_config(config.with_overrides({"sim.seed": first}))
        plot_offsets(
            spec,
            shown,
            files["offsets_png"],
            limit=OFF_COURSE,
            title=f"each strategy's final lap alone on seed {first}: offset from the centre line "
            f"(dotted: off the course at {OFF_COURSE} m)",
        )
        plot_laps(
            spec,
            list(shown.values()),
            files["trajectories_png"],
            title=f"the learned novices alone on seed {first}",
            names=list(shown),
        )
    _write_csv(files["results_csv"], runs)
    files["results_md"].write_text(_results_md(experts, groups, runs))
    return files


CSV_FIELDS = (
    "kind",
    "strategy",
    "seed",
    "taught_on_seed",
    *(f"labels_{s.replace(':', '_')}" for s in LABEL_SOURCES),
    "labels_expert_total",
    "queries",
    "query_ticks",
    "teaching_collisions",
    "collisions",
    "finished",
    "success",
    "rms_distance_m",
    "max_distance_m",
    "teaching_laps",
    "novice_points",
    "wall_time_s",
)


def _csv_rows(runs: Sequence[Mapping[str, Any]]) -> Iterable[dict[str, Any]]:
    """One row per teaching run (its final lap alone), then one per held-out lap."""
    for r in runs:
        yield {
            "kind": "teach",
            "strategy": r["strategy"],
            "seed": r["seed"],
            "taught_on_seed": r["seed"],
            **{f"labels_{s.replace(':', '_')}": r["labels_by_source"].get(s, 0) for s in LABEL_SOURCES},
            "labels_expert_total": r["labels_expert"],
            "finished": r["final_lap"]["finished"],
            "rms_distance_m": f"{r['rms_distance_m']:.4f}",
            "max_distance_m": f"{lap_from_json(r['final_lap']).max_distance:.4f}",
            **{k: r[k] for k in CSV_FIELDS if k in r and k not in ("seed", "strategy", "rms_distance_m")},
        }
    for r in runs:
        for h in r["heldout"]:
            yield {
                "kind": "heldout",
                "strategy": r["strategy"],
                "seed": h["seed"],
                "taught_on_seed": r["seed"],
                "collisions": h["collisions"],
                "finished": h["finished"],
                "success": h["success"],
                "rms_distance_m": f"{h['rms_distance_m']:.4f}",
                "wall_time_s": h["wall_time_s"],
            }


def _write_csv(path: Path, runs: Sequence[Mapping[str, Any]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, CSV_FIELDS)
        w.writeheader()
        w.writerows(_csv_rows(runs))


def _num(x: float) -> str:
    """A count as a whole number, a distance to three significant digits."""
    return f"{x:.0f}" if abs(x) >= 100 else f"{x:.3g}"


def findings(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[str]:
    """The paper's claims checked on the same seeds, each with its numbers, whichever way it came out:
    LIRA needs fewer human labels than No Expert (Fig. 6) and keeps closer to the centre line than
    the baselines (Table II), and how much of its teaching the experts did."""
    by_seed = {s: {r["seed"]: r for r in runs} for s, runs in groups.items()}
    lines = []
    for other, field, what in (
        ("no-expert", "labels_human", "need fewer human labels than No Expert"),
        ("averaging", "labels_human", "need fewer human labels than Expert Averaging"),
        ("no-expert", "rms_distance_m", "keep a lower RMS distance than No Expert"),
        ("averaging", "rms_distance_m", "keep a lower RMS distance than Expert Averaging"),
    ):
        if "lira" not in by_seed or other not in by_seed:
            continue
        seeds = sorted(set(by_seed["lira"]) & set(by_seed[other]))
        if not seeds:
            continue
        ours = [by_seed["lira"][k][field] for k in seeds]
        theirs = [by_seed[other][k][field] for k in seeds]
        wins = sum(a < b for a, b in zip(ours, theirs, strict=True))
        mean_ours, mean_theirs = statistics.fmean(ours), statistics.fmean(theirs)
        verdict = "yes" if mean_ours < mean_theirs else "no"
        lines.append(
            f"- Does LIRA {what}? **{verdict}**: mean {_num(mean_ours)} vs {_num(mean_theirs)} "
            f"(ratio {mean_ours / mean_theirs:.2f}); lower on {wins} of {len(seeds)} seeds."
        )
    if groups.get("lira"):
        expert = sum(r["labels_expert"] for r in groups["lira"])
        total = expert + sum(r["labels_human"] for r in groups["lira"])
        lines.append(
            f"- Share of LIRA's labels given by the experts: {expert / max(total, 1):.0%} "
            f"({expert} of {total})."
        )
    ok = {s: sum(r["success"] for r in runs) for s, runs in groups.items()}
    lines.append(
        "- Novices that drove the course alone within the teaching-lap limit: "
        + ", ".join(f"{PAPER_NAMES.get(s, s)} {n}/{len(groups[s])}" for s, n in ok.items())
        + " (a run that hit the limit is counted with the labels it took and its last lap alone)."
    )
    held = {s: [h for r in runs for h in r["heldout"]] for s, runs in groups.items()}
    lines.append(
        "- Held-out layouts driven alone without a collision: "
        + ", ".join(
            f"{PAPER_NAMES.get(s, s)} {sum(h['success'] for h in laps)}/{len(laps)}"
            for s, laps in held.items()
        )
        + "."
    )
    return lines


IV_HEADER = (
    "Strategy",
    "asked",
    "safety",
    "stall",
    "asked share",
    "per teaching lap (asked / safety / stall)",
    "ticks held (asked / safety / stall)",
    "queries",
)


def interventions_table(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows: the scripted user's interventions by reason, summed over each strategy's runs."""
    rows = []
    for s, runs in groups.items():
        counts = {r: sum(run["interventions"].get(r, 0) for run in runs) for r in REASONS}
        ticks = {r: sum(run["corrected_ticks"].get(r, 0) for run in runs) for r in REASONS}
        laps = max(1, sum(run["teaching_laps"] for run in runs))
        total = sum(counts.values())
        rows.append(
            [
                PAPER_NAMES.get(s, s),
                *(str(counts[r]) for r in REASONS),
                f"{counts['asked'] / max(total, 1):.0%}",
                " / ".join(f"{counts[r] / laps:.1f}" for r in REASONS),
                " / ".join(str(ticks[r]) for r in REASONS),
                str(sum(run["queries"] for run in runs)),
            ]
        )
    return rows


DRIVERS = ("novice", "expert", "average", "other")
UO_HEADER = ("Strategy", "stepped in unasked", *(f"over {d}" for d in DRIVERS))


def _unasked_over(runs: Sequence[Mapping[str, Any]]) -> Counter[str]:
    """Who drove when the user stepped in unasked, summed over ``runs`` (sources grouped)."""
    found: Counter[str] = Counter()
    for run in runs:
        for source, n in run.get("unasked_over", {}).items():
            kind = source.split(":")[0]
            found[kind if kind in DRIVERS else "other"] += n
    return found


def unasked_table(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows: who was driving each time the user stepped in for safety or a stall, per strategy."""
    rows = []
    for s, runs in groups.items():
        found = _unasked_over(runs)
        total = sum(found.values())
        rows.append(
            [
                PAPER_NAMES.get(s, s),
                str(total),
                *(f"{found[k]} ({found[k] / max(total, 1):.0%})" for k in DRIVERS),
            ]
        )
    return rows


def _all_laps(runs: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Every lap driven: teaching, alone and held-out, with its sim and wall time."""
    return [lap for r in runs for lap in (*r.get("laps", ()), *r["heldout"]) if lap.get("sim_time_s")]


def timing_lines(runs: Sequence[Mapping[str, Any]]) -> list[str]:
    """How long the runs took, and how even the laps were: wall time per simulated second of driving
    (first tick to last), apart from each lap's fixed cost of building the world and the sessions."""
    laps = _all_laps(runs)
    if not laps:
        return ["- No lap timings kept."]
    driving = all("driving_time_s" in lap for lap in laps)  # runs kept before it was measured have none
    key = "driving_time_s" if driving else "wall_time_s"
    rates = sorted(lap[key] / lap["sim_time_s"] for lap in laps)
    median = statistics.median(rates)
    walls = [r["wall_time_s"] for r in runs]
    lines = [
        f"- {len(runs)} runs, {statistics.fmean(walls):.0f} s wall each on average "
        f"({min(walls):.0f}-{max(walls):.0f} s), {sum(walls) / 60:.0f} min of runs in all.",
        f"- {len(laps)} laps: median {1000 * median:.1f} ms of wall time per simulated second "
        f"{'of driving' if driving else '(the whole lap, set-up included)'}; the slowest "
        f"{1000 * rates[-1]:.1f} ms ({rates[-1] / median:.1f}x the median).",
    ]
    if driving:
        setup = statistics.median(lap["wall_time_s"] - lap["driving_time_s"] for lap in laps)
        lines.append(f"- Setting a lap up and closing it (world, sessions): median {setup:.2f} s a lap.")
    lines.append(
        "- Lockstep periods stepped without the teach node's answer: "
        f"{sum(lap.get('step_timeouts', 0) for lap in laps if lap.get('finished'))} in laps driven to the "
        f"end, {sum(lap.get('step_timeouts', 0) for lap in laps if not lap.get('finished'))} in laps stopped "
        "because they had failed (the period in which the stop came)."
    )
    return lines


def _results_md(
    experts: Sequence[Mapping[str, Any]],
    groups: Mapping[str, Sequence[Mapping[str, Any]]],
    runs: Sequence[Mapping],
) -> str:
    seeds = sorted({r["seed"] for r in runs})
    length = runs[0]["final_lap"]["course_length"] if runs else 0.0
    heldout = sorted({h["seed"] for r in runs for h in r["heldout"]})
    return (
        "\n\n".join(
            [
                "# LIRA in simulation: the paper's experiments reproduced",
                f"Paper-course of {length:.0f} m (the paper: 120 m, 21 obstacles on the line); course seeds "
                f"{', '.join(map(str, seeds))}; strategies {', '.join(groups)}. Each novice is taught by the "
                "scripted teacher until it drives the course alone without a collision (or the teaching-lap "
                "limit is reached). Produced by `lira-hw experiment`; per-run figures in `results.csv`.",
                "## Findings",
                "\n".join(findings(groups)),
                "## Table I: labels the experts needed to drive their training world alone",
                _markdown(T1_HEADER, table1(experts)),
                "## Fig. 6: labels given while teaching the novice",
                "The paper shows these only as a box plot (no numbers), so there is no paper column; "
                "its finding is that LIRA needs the fewest human labels. Box plot: `human_labels.png`.",
                _markdown(F6_HEADER, fig6(groups)),
                "![human labels per strategy](human_labels.png)",
                "## Table II: RMS distance to the centre line of each learned policy driving alone",
                "The final novice-alone lap of each run (the lap that ended teaching).",
                _markdown(T2_HEADER, table2(groups)),
                "## Held-out courses: the learned policies on layouts never taught",
                "Each learned novice drives the paper-course alone on seeds "
                f"{', '.join(map(str, heldout)) or 'none'} (not in the paper).",
                _markdown(HO_HEADER, heldout_table(groups)),
                "## Who stepped in, and why",
                "The scripted user (`sim/gamepad.py`) answers every query, steps in unasked only for "
                "safety (a collision predicted within its horizon, the robot off the course) or a stall, "
                "and is the same user, with the same parameters, for every strategy. Interventions are "
                "counted over all teaching laps of all seeds; each holds blue for the ticks shown, and "
                "every tick it holds blue is a human label.",
                _markdown(IV_HEADER, interventions_table(groups)),
                "Who was driving each time the user stepped in unasked (the source of the teach node's "
                "last decision before it did): a confident novice, an expert LIRA chose, the experts' "
                "average, or other (the robot creeping while it asked, or no decision yet).",
                _markdown(UO_HEADER, unasked_table(groups)),
                f"## Offsets from the centre line (seed {seeds[0] if seeds else '-'})",
                "Each strategy's final lap alone: the offset against the distance along the course, "
                "obstacles as black bands where they stand, each tick coloured by who drove.",
                "![offset from the centre line along the course](offsets.png)",
                f"## Trajectories (seed {seeds[0] if seeds else '-'})",
                "The same laps over the course, obstacles to scale.",
                "![the learned novices alone](trajectories.png)",
                "## Wall time",
                "\n".join(timing_lines(runs)),
            ]
        )
        + "\n"
    )


def print_tables(
    console: Console, experts: Sequence[Mapping], groups: Mapping[str, Sequence[Mapping]]
) -> None:
    """The three tables and the held-out one on the terminal."""
    for title, header, rows in (
        ("Table I: expert training labels", T1_HEADER, table1(experts)),
        ("Fig. 6: labels while teaching", F6_HEADER, fig6(groups)),
        ("Table II: RMS distance to the centre line", T2_HEADER, table2(groups)),
        ("held-out courses", HO_HEADER, heldout_table(groups)),
        ("the user stepped in", IV_HEADER, interventions_table(groups)),
        ("who drove when the user stepped in unasked", UO_HEADER, unasked_table(groups)),
    ):
        t = Table(*header, title=title)
        for row in rows:
            t.add_row(*row)
        console.print(t)
