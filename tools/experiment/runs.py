"""The experiment's runs: one (strategy, seed) run as a ``Job``, taught and driven in a worker process
(or on a Dask worker), kept as JSON under the digest of the settings that shape it and resumed from
there. ``tools.experiment.command`` schedules them; ``tools.experiment.reports`` writes what they found.
"""

from __future__ import annotations

import faulthandler
import json
import os
import signal
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console

from lira_hw.config import Config
from lira_hw.errors import ExperimentError, LiraError
from tools.experiment.reports import lap_to_json
from tools.teaching.keys import write_json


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


def _private_bus(config: Config) -> Config:
    """The config on a loopback port of its own, so parallel workers' buses never cross."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return config.with_overrides({"bus.port": port, "robot.name": f"experiment{os.getpid()}p{port}"})


def in_worker(what: str, fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)``, with a project error turned into one that crosses back from a worker process."""
    try:
        return fn(*args)
    except LiraError as exc:
        raise ExperimentError(f"{what}: {exc}") from None


def run_job(job: Job) -> dict[str, Any]:
    """Teach a novice with one strategy on one seed, evaluate it on held-out seeds, keep it as JSON."""
    return in_worker(f"{job.strategy} seed {job.seed}", _run_job, job)


def _run_job(job: Job) -> dict[str, Any]:
    """Teach (unless a kept run has the teaching part), then drive the held-out seeds not yet driven.

    The teaching result is kept before the held-out laps, and after each of them, so an interrupted
    run redoes only what is missing; held-out laps reload the learned novice from its policy set.
    """
    from lira_hw.learning.policy_set import load_policy_set
    from lira_hw.learning.strategy import NoviceAlone
    from tools.teaching.laps import run_lap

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
                write_json(job.path, result)
                print(f"held-out seed {seed}: {driven[seed]}", file=log, flush=True)
        finally:
            faulthandler.unregister(signal.SIGUSR1)
    return result | {"heldout": [driven[s] for s in job.heldout]}


def _teach_run(job: Job, config: Config, run_dir: Path, log: Any) -> dict[str, Any]:
    """The teaching part of a run: taught until the novice drives alone; kept, with the novice."""
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set
    from tools.experiment.effort import effort_curve
    from tools.teaching.session import TeachingRecord, teach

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
    write_json(job.path, result)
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
