"""``lira-hw experiment``: reproduce the paper's experiments in simulation.

Sect. IV-A and IV-B, Tables I and II, Fig. 6, and how much their findings depend on the user
(``--sweep``).

1. The two experts are trained by demonstration in their own worlds for ``--world`` once (the
   paper-course: LiDAR in the forest, camera on the line; the corridor: LiDAR in the forest, camera in
   the empty corridor), and kept in ``OUT/experts`` (``OUT/experts-corridor``); their labels are Table I.
2. For each strategy (no-expert, averaging, lira) and course seed, a new novice is taught in the world
   by the scripted teacher until it drives the course alone without a collision
   (``tools.sim_teaching.teach``); labels by source are Fig. 6, the RMS distance to the centre line of its
   final lap alone is Table II.
3. Each learned novice then drives course layouts it was never taught on (held-out seeds).
4. With ``--sweep teacher.KEY=VALUE`` (repeatable), the same runs again for each other scripted user,
   with the same experts, and ``OUT/sensitivity.md`` compares the users.

Every finished (strategy, seed) run is kept as JSON in ``OUT/runs/KEY``, KEY a digest of the settings
that shape it (the user among them), so an interrupted experiment resumes where it stopped and one
user's runs are never taken for another's; runs are spread over worker processes, each with its own
bus port, or over a Dask cluster. The report is written by ``tools.reports``.
"""

from __future__ import annotations

import argparse
import contextlib
import faulthandler
import hashlib
import json
import os
import shutil
import signal
import socket
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from lira_hw.config import Config, choices, defaults, parse_override
from lira_hw.errors import ConfigError, ExperimentError, LiraError
from sim.gamepad import UserParams
from sim.world import SENSOR_WORLDS, SENSORS
from tools.reports import by_strategy, lap_to_json, print_tables, write_results

# The strategies in the order the reports show them: the baselines, then LIRA.
STRATEGIES = tuple(sorted(choices("teach.strategy"), key=lambda s: s == "lira"))
QUICK = {"sim.length": 25.0}
SEEDS = 10
QUICK_SEEDS = 2
HELDOUT_BASE = 1000
# The scripted user's own keys (``[teacher]`` as ``sim.gamepad.UserParams`` reads it): what --sweep
# varies; the experts' training never reads them, so every user is taught with the same experts.
USER_KEYS = tuple(UserParams.__dataclass_fields__)


def simulates(args: argparse.Namespace) -> bool:
    """Always: it runs on simulated time, on a bus of its own."""
    return True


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
    experts: str = "experts"  # the folder under ``out`` of the experts it is taught with

    @property
    def run_dir(self) -> Path:
        """The run's folder (its novice, its logs), under the folder of its settings' key."""
        return Path(self.out) / "runs" / self.key / f"{self.strategy}-seed{self.seed}"

    @property
    def path(self) -> Path:
        """Where the finished run is kept."""
        return self.run_dir.with_suffix(".json")


def settings_key(config: Config, **extra: Any) -> str:
    """A digest of everything that shapes a result, so a run kept from other settings is not reused."""
    sections = {s: dict(v) for s, v in config.items() if s not in ("bus", "robot", "record")}
    text = json.dumps({"config": sections, **extra}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def experts_key(config: Config) -> str:
    """The digest of what shapes the experts: the settings without the scripted user's own keys."""
    return settings_key(config.with_overrides({f"teacher.{k}": defaults()["teacher"][k] for k in USER_KEYS}))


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
    run_dir = job.run_dir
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
    from tools.effort import effort_curve
    from tools.sim_teaching import TeachingRecord, teach

    started = time.monotonic()
    experts = load_policy_set(Path(job.out) / job.experts, config).experts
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
        "effort_curve": effort_curve([lap for lap in laps if lap.teaching]),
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
    if data.get("key") != job.key or not (job.run_dir / "policies").is_dir():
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
    """Both experts for the world of ``config`` in their folder under ``out`` (trained now if missing
    or from other settings); Table I rows."""
    from lira_hw.learning.policy import make_novice
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set
    from tools.expert_training import experts_dir

    world = config["sim"]["world"]
    where = experts_dir(out, world)
    meta, key = where.with_suffix(".json"), experts_key(config)
    try:
        kept = json.loads(meta.read_text())
    except (OSError, ValueError):
        kept = {}
    if not retrain and kept.get("key") == key and (where / "manifest.json").exists():
        say(f"experts loaded from {where} (trained earlier with these settings)")
        return kept["reports"]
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
    rows = [asdict(reports[s]) | {"total_labels": reports[s].total_labels} for s in SENSORS]
    _write_json(meta, {"key": key, "reports": rows})
    for r in rows:
        say(f"{r['sensor']} expert: {r['total_labels']} labels in {len(r['labels'])} rounds")
    return rows


def run(args: argparse.Namespace, config: Config) -> int:
    """The whole experiment (resuming kept runs); 0 once its results are written, whatever they show."""
    from tools.expert_training import experts_dir
    from tools.sensitivity import user_dir, write_sensitivity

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
            _write_json(out / "runs" / key / "settings.json", {"user": name, "config": sections})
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
    """The kept experts' own key: new experts make every kept run stale."""
    try:
        return json.loads(where.with_suffix(".json").read_text())["key"] + str(
            (where / "manifest.json").stat().st_mtime_ns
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
