"""``lira-hw experiment``: reproduce the paper's experiments in simulation.

Sect. IV-A and IV-B, Tables I and II, Fig. 6, and how much their findings depend on the user
(``--sweep``).

1. The two experts are trained by demonstration in their own worlds for ``--world`` once (the
   paper-course: LiDAR in the forest, camera on the line; the corridor: LiDAR in the forest, camera in
   the empty corridor), and kept in ``OUT/experts`` (``OUT/experts-corridor``); their labels are Table I.
2. For each strategy (no-expert, averaging, lira) and course seed, a new novice is taught in the world
   by the scripted teacher until it drives the course alone without a collision
   (``tools.teaching.session.teach``); labels by source are Fig. 6, the RMS distance to the centre line of its
   final lap alone is Table II.
3. Each learned novice then drives course layouts it was never taught on (held-out seeds).
4. With ``--sweep teacher.KEY=VALUE`` (repeatable), the same runs again for each other scripted user,
   with the same experts, and ``OUT/sensitivity.md`` compares the users.

Every finished (strategy, seed) run is kept as JSON in ``OUT/runs/KEY``, KEY a digest of the settings
that shape it (the user among them), so an interrupted experiment resumes where it stopped and one
user's runs are never taken for another's; runs are spread over worker processes, each with its own
bus port, or over a Dask cluster. A run is ``tools.experiment.runs``; the report is written by
``tools.experiment.reports``.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lira_hw.config import Config, choices, defaults, parse_override
from lira_hw.errors import ConfigError, LiraError
from sim.world import SENSOR_WORLDS, SENSORS
from tools.experiment.reports import by_strategy, print_tables, write_results
from tools.experiment.runs import Job, in_worker, kept_result, run_job
from tools.teaching.keys import (
    USER_KEYS,
    experts_key,
    experts_meta,
    record_experts,
    settings_key,
    stored_experts_key,
    write_json,
)

# The strategies in the order the reports show them: the baselines, then LIRA.
STRATEGIES = tuple(sorted(choices("teach.strategy"), key=lambda s: s == "lira"))
QUICK = {"sim.length": 25.0}
SEEDS = 10
QUICK_SEEDS = 2
HELDOUT_BASE = 1000


SIMULATED = True  # runs on simulated time, on a bus of its own


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw experiment``."""
    parser.add_argument("--out", metavar="DIR", default="runs/experiment", help="where results go")
    parser.add_argument(
        "--world",
        choices=tuple(SENSOR_WORLDS),
        default="paper-course",
        help="the paper's simulated course (results.md) or its corridor (Sect. IV-B, corridor.md)",
    )
    parser.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="teacher.KEY=VALUE",
        help="also run every strategy and seed for a scripted user with this setting (repeatable), and "
        "compare the users in OUT/sensitivity.md",
    )
    parser.add_argument(
        "--seeds", type=int, help=f"course seeds per strategy (default {SEEDS}; --quick {QUICK_SEEDS})"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"the 25 m paper-course (the corridor as it is) and {QUICK_SEEDS} seeds, for a first look",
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


def users(config: Config, sweep: Sequence[str]) -> dict[str, Config]:
    """The scripted users to teach with, by name: the configured one, then one per ``--sweep`` setting."""
    found = {user_name(config): config}
    for text in sweep:
        dotted, value = parse_override(text)
        section, _, key = dotted.partition(".")
        if section != "teacher" or key not in USER_KEYS:
            raise ConfigError(
                "--sweep",
                f"{dotted!r} is not the scripted user's; one of teacher.{', teacher.'.join(USER_KEYS)}",
            )
        user = config.with_overrides({dotted: value})
        found[user_name(user)] = user
    return found


def user_name(config: Config) -> str:
    """A user by its settings apart from the default user's: "default user", or "teacher.KEY=VALUE"."""
    changed = [
        f"teacher.{k}={config['teacher'][k]:g}"
        for k in USER_KEYS
        if config["teacher"][k] != defaults()["teacher"][k]
    ]
    return ", ".join(changed) or "default user"


def _train_expert_job(sensor: str, sections: dict[str, dict[str, Any]], where: str) -> Any:
    """Train one expert by demonstration into a policy set of its own (a worker's part of Table I)."""
    from tools.teaching.experts import train_and_store

    return in_worker(f"{sensor} expert", train_and_store, sensor, Config(sections), Path(where))


def experts_ready(
    config: Config, out: Path, *, retrain: bool, pool: Executor | None, say: Callable[[str], None]
) -> list[dict[str, Any]]:
    """Both experts for the world of ``config`` in their folder under ``out`` (trained now if missing
    or from other settings); Table I rows."""
    from lira_hw.learning.policy import make_novice
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set
    from tools.teaching.experts import experts_dir

    world = config["sim"]["world"]
    where = experts_dir(out, world)
    key = experts_key(config)
    if not retrain and stored_experts_key(where) == key and (where / "manifest.json").exists():
        say(f"experts loaded from {where} (trained earlier with these settings)")
        return json.loads(experts_meta(where).read_text())["reports"]
    trained_in = SENSOR_WORLDS[world]
    say(
        "training the experts by demonstration: "
        f"LiDAR in the {trained_in['lidar']}, camera in the {trained_in['camera']}"
    )
    sections = {s: dict(v) for s, v in config.items()}
    parts = {s: where.with_name(f"{where.name}.parts") / s for s in SENSORS}
    if pool is not None:
        futures = {s: pool.submit(_train_expert_job, s, sections, str(parts[s])) for s in SENSORS}
        reports = {s: f.result() for s, f in futures.items()}
    else:
        reports = {s: _train_expert_job(s, sections, str(parts[s])) for s in SENSORS}
    experts = [load_policy_set(parts[s], config).experts[0] for s in SENSORS]
    experts.sort(key=lambda e: e.name)
    save_policy_set(where, experts, make_novice(experts, config), config)
    shutil.rmtree(parts["lidar"].parent, ignore_errors=True)
    rows = [reports[s].row() for s in SENSORS]
    record_experts(where, key, rows)
    for r in rows:
        say(f"{r['sensor']} expert: {r['total_labels']} labels in {len(r['labels'])} rounds")
    return rows


def run(args: argparse.Namespace, config: Config) -> int:
    """The whole experiment (resuming kept runs); 0 once its results are written, whatever they show."""
    from tools.experiment.sensitivity import user_dir, write_sensitivity
    from tools.teaching.experts import experts_dir

    console = Console()
    started = time.monotonic()
    quick = args.quick and args.world == "paper-course"
    config = config.with_overrides({"sim.world": args.world, **(QUICK if quick else {})})
    taught_by = users(config, args.sweep)
    seeds = args.seeds if args.seeds is not None else (QUICK_SEEDS if args.quick else SEEDS)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    heldout = tuple(HELDOUT_BASE + i for i in range(args.heldout))
    workers = max(1, args.workers)
    where = f"the Dask cluster at {args.scheduler}" if args.scheduler else f"{workers} worker(s)"
    experts_at = experts_dir(out, args.world)
    with executor(args.scheduler, workers) as pool:
        console.rule("experts (Table I)")
        with console.status("experts: loading, or training both by demonstration (minutes)"):
            experts = experts_ready(config, out, retrain=args.retrain, pool=pool, say=console.print)
        console.print(f"experts ready after {time.monotonic() - started:.0f} s")
        jobs: dict[str, list[Job]] = {}
        for name, user in taught_by.items():
            key = settings_key(user, laps=args.laps, experts=_experts_key(experts_at))
            sections = {s: dict(v) for s, v in user.items()}
            jobs[name] = [
                Job(s, seed, sections, str(out), args.laps, heldout, args.record, key, experts_at.name)
                for seed in range(seeds)
                for s in args.strategies
            ]
            write_json(out / "runs" / key / "settings.json", {"user": name, "config": sections})
        every = [j for js in jobs.values() for j in js]
        results: dict[tuple[str, str, int], dict[str, Any]] = {}
        for job in every:
            kept = kept_result(job)
            if kept is not None:
                results[(job.key, job.strategy, job.seed)] = kept
        todo = [j for j in every if (j.key, j.strategy, j.seed) not in results]
        length = config["sim"]["length"] or default_length(args.world)
        console.rule(
            f"teaching: {len(every)} runs in the {length:.0f} m {args.world}, "
            f"{len(taught_by)} user(s), {where}"
        )
        console.print(f"reused {len(results)} kept runs, computing {len(todo)}")
        stage = time.monotonic()
        _run_jobs(todo, pool, results, console)
        if todo:
            busy = sum(results[(j.key, j.strategy, j.seed)]["wall_time_s"] for j in todo)
            console.print(
                f"teaching stage: {time.monotonic() - stage:.0f} s wall for {busy:.0f} s of runs on {where}"
            )
    by_user = {name: [results[(j.key, j.strategy, j.seed)] for j in js] for name, js in jobs.items()}
    if args.sweep:  # each user's full report apart, so that no sweep overwrites OUT's own report
        for name, runs in by_user.items():
            user_out = out / "users" / user_dir(name)
            user_out.mkdir(parents=True, exist_ok=True)
            write_results(user_out, taught_by[name], experts, runs, args.strategies)
            print_tables(console, experts, by_strategy(runs, args.strategies), title=name)
        files = {"sensitivity_md": write_sensitivity(out, args.world, by_user, args.strategies)}
    else:
        runs = next(iter(by_user.values()))
        files = write_results(out, config, experts, runs, args.strategies)
        print_tables(console, experts, by_strategy(runs, args.strategies))
    wall = time.monotonic() - started
    console.print(f"computed {len(todo)} runs, reused {len(every) - len(todo)}; wall time {wall:.0f} s")
    for name, path in files.items():
        console.print(f"{name}: {path}")
    return 0


def default_length(world: str) -> float:
    """The length of ``world`` as it is made by default [m]."""
    from sim.world import WORLDS

    return WORLDS[world].length


def _experts_key(where: Path) -> str:
    """The kept experts' own key and a digest of their files: other experts make every kept run
    stale, a copy of the same ones (``cp`` without ``-p``, a cluster's shared folder) does not."""
    stored = stored_experts_key(where)
    if stored is None:
        return ""
    try:
        digest = hashlib.sha256()
        for path in sorted(p for p in where.iterdir() if p.is_file()):
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
        return stored + digest.hexdigest()[:16]
    except OSError:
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
    results: dict[tuple[str, str, int], dict[str, Any]],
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
            results[(result["key"], result["strategy"], result["seed"])] = result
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
