"""``lira-hw sim``: the simulated teaching session, start to finish, with no hardware.

1. Experts: load them from ``--policies`` or train both by demonstration in their worlds for
   ``--world`` (paper-course: LiDAR in the forest, camera on the line; corridor: LiDAR in the forest,
   camera in the empty corridor) and keep them there for next time; prints the paper's Table I.
2. Teach a new novice in ``--world`` with the scripted teacher at the gamepad, in lockstep over
   the real bus, recording every message to MCAP; after each teaching lap the novice drives a lap
   alone, and teaching stops once it finishes without a collision (or after ``--laps``).
3. Summary: labels by source, queries, collisions, success, RMS distance to the centre line, wall
   time; the person's effort (hand-offs, seconds at the gamepad and their share of the driving) and
   the check on the scripted user (its longest hold without progress, such ticks, resets); PNGs of
   the trajectories and of the offset along the course, coloured by who drove; ``--json`` for scripts.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from lira_hw.config import Config, choices
from lira_hw.errors import PolicyError
from sim.world import SENSOR_WORLDS, SENSORS
from tools.teaching.keys import experts_key, record_experts, stored_experts_key

if TYPE_CHECKING:  # the policies (torch) load only where they are used
    from lira_hw.learning.policy import GPPolicy

QUICK = {"sim.length": 25.0}  # the paper-course only: the corridor is short already (24 m)
REASONS = ("asked", "safety", "stall")  # why the scripted user took the gamepad (sim.gamepad)


SIMULATED = True  # runs on simulated time, on a bus of its own
JOINS = True  # ... unless --join: the configured bus


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw sim``."""
    parser.add_argument("--out", metavar="DIR", default="runs/sim", help="where logs, plots and policies go")
    parser.add_argument(
        "--policies",
        metavar="DIR",
        help="experts to load, or where to keep trained ones (default: OUT/experts)",
    )
    parser.add_argument("--strategy", choices=choices("teach.strategy"), help="default: teach.strategy")
    parser.add_argument(
        "--world",
        choices=tuple(SENSOR_WORLDS),
        default="paper-course",
        help="where the novice is taught: the paper's simulated course, or its corridor (Sect. IV-B)",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="a short paper-course (25 m) for a first look (the corridor: as is)",
    )
    parser.add_argument("--seed", type=int, help="course layout seed (default: sim.seed)")
    parser.add_argument("--laps", type=int, default=8, help="teaching laps at most (default: 8)")
    parser.add_argument("--retrain", action="store_true", help="train the experts even if some are stored")
    parser.add_argument("--no-record", action="store_true", help="do not write MCAP logs")
    parser.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    parser.add_argument("--gamepad", choices=("teacher", "hw"), default="teacher", help="who teaches")
    parser.add_argument("--gui", action="store_true", help="show the PyBullet window")


@dataclass
class TeachingRecord:
    """What a simulated teaching session did: the expert reports, the laps, and where it wrote things."""

    expert_reports: list[Any] = field(default_factory=list)
    laps: list[Any] = field(default_factory=list)
    files: dict[str, str] = field(default_factory=dict)
    wall_time: float = 0.0

    def summary(self, strategy: str) -> dict[str, Any]:
        """The figures of the session (teaching summed over its laps, driving from the last lap alone)."""
        teaching = [lap for lap in self.laps if lap.teaching]
        final = next((lap for lap in reversed(self.laps) if not lap.teaching), None)
        labels: Counter[str] = Counter()
        interventions: Counter[str] = Counter()
        corrected: Counter[str] = Counter()
        unasked_over: Counter[str] = Counter()
        for lap in teaching:
            labels.update(lap.labels)
            interventions.update(lap.interventions)
            corrected.update(lap.corrected_ticks)
            unasked_over.update(lap.unasked_over)
        return {
            "strategy": strategy,
            "success": bool(final and final.success),
            "collisions": final.collisions if final else None,
            "rms_distance_m": final.rms_distance if final else None,
            "mean_offset_m": final.mean_offset if final else None,
            "teaching_laps": len(teaching),
            "labels_human": labels.get("human", 0),
            "labels_expert": sum(n for s, n in labels.items() if s != "human"),
            "labels_by_source": dict(labels),
            "interventions": {r: interventions.get(r, 0) for r in REASONS},
            "interventions_per_lap": [{r: lap.interventions.get(r, 0) for r in REASONS} for lap in teaching],
            "corrected_ticks": {r: corrected.get(r, 0) for r in REASONS},
            "unasked_over": dict(unasked_over),
            "queries": sum(lap.queries for lap in teaching),
            "query_ticks": sum(lap.query_ticks for lap in teaching),
            **effort(teaching),
            "teaching_collisions": sum(lap.collisions for lap in teaching),
            "laps": [lap_summary(lap) for lap in self.laps],
            "expert_labels_table1": {r.sensor: r.total_labels for r in self.expert_reports},
            "wall_time_s": round(self.wall_time, 1),
            "files": self.files,
        }


def effort(laps: list[Any]) -> dict[str, Any]:
    """The person's effort over ``laps``: hand-offs, time at the gamepad and its share of the driving,
    and the check on the scripted user: the longest hold without progress, such ticks, and resets."""
    ticks = sum(len(lap.ticks) for lap in laps)
    return {
        "handoffs": sum(lap.handoffs for lap in laps),
        "human_seconds": round(sum(lap.human_seconds for lap in laps), 1),
        "human_control_share": round(sum(lap.human_ticks for lap in laps) / ticks, 4) if ticks else 0.0,
        "longest_held_without_progress_s": round(
            max((lap.longest_held_without_progress for lap in laps), default=0.0), 1
        ),
        "ticks_held_without_progress": sum(lap.ticks_held_without_progress for lap in laps),
        "resets": sum(lap.resets for lap in laps),
    }


def lap_summary(lap: Any) -> dict[str, Any]:
    """One lap's figures: labels, queries, the person's effort, the user's interventions by reason,
    sim and wall time."""
    return {
        "teaching": lap.teaching,
        "finished": lap.finished,
        "collisions": lap.collisions,
        "success": lap.success,
        "labels": dict(lap.labels),
        "queries": lap.queries,
        **effort([lap]),
        "interventions": {r: lap.interventions.get(r, 0) for r in REASONS},
        "corrected_ticks": {r: lap.corrected_ticks.get(r, 0) for r in REASONS},
        "sim_time_s": round(lap.sim_time, 1),
        "wall_time_s": round(lap.wall_time, 2),
        "driving_time_s": round(lap.driving_time, 2),
        "step_timeouts": lap.step_timeouts,
        "stale_ticks": lap.stale_ticks,
    }


def load_or_train_experts(
    config: Config,
    policies: Path,
    *,
    retrain: bool,
    say: Any,
    log_dir: Path | None = None,
    own: bool = False,
) -> tuple[list[GPPolicy], list[Any]]:
    """The experts stored at ``policies`` if they fit the config; else both trained now and stored.

    Experts trained here record their settings' key beside them (``keys.experts_meta``) and are
    trained anew once the settings or a demonstrator's law differ. Experts that record no key are
    kept, unless ``policies`` is this command's ``own`` folder (then an older release trained them).
    Demonstrations of a new training go to MCAP logs in ``log_dir`` (for ``lira-hw relearn``).
    """
    from lira_hw.learning.policy_set import load_policy_set
    from tools.teaching.experts import train_and_store

    kept = None if retrain else _kept_experts(config, policies, say, own)
    if kept is not None:
        return kept, []
    reports = [train_and_store(s, config, policies, progress=say, log_dir=log_dir) for s in SENSORS]
    record_experts(policies, experts_key(config), [r.row() for r in reports])
    return load_policy_set(policies, config).experts, reports


def _kept_experts(config: Config, policies: Path, say: Any, own: bool) -> list[GPPolicy] | None:
    """Both experts stored at ``policies`` if nothing says other settings trained them; else None."""
    from lira_hw.learning.policy_set import load_policy_set

    if not (policies / "manifest.json").exists():
        return None
    stored = stored_experts_key(policies)
    if stored != experts_key(config) and (own or stored is not None):
        say(f"[yellow]the experts at {policies} were trained with other settings or demonstrators[/]")
        return None
    try:
        experts = load_policy_set(policies, config).experts
    except PolicyError as exc:
        say(f"[yellow]not using {policies}: {exc}; training new experts[/]")
        return None
    if {e.name for e in experts} != {"lidar", "camera"}:
        return None
    say(f"loaded the experts from {policies}")
    return experts


def teach(
    config: Config,
    experts: list[GPPolicy],
    strategy_name: str,
    out: Path,
    *,
    laps: int,
    record: bool,
    gamepad: str = "teacher",
    console: Console | None = None,
) -> tuple[list[Any], Any]:
    """Teaching laps, each followed by the novice alone, until it drives the course; (laps, strategy)."""
    from lira_hw.learning.policy import make_novice
    from lira_hw.learning.strategy import NoviceAlone, make_strategy
    from tools.teaching.laps import run_lap

    strategy = make_strategy(strategy_name, experts, make_novice(experts, config), config)
    done: list[Any] = []
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.0f}/{task.total:.0f} m"),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as bar:
        for k in range(laps):
            for teaching in (True, False):
                name = f"lap {k + 1} {'teaching' if teaching else 'novice alone'}"
                task = bar.add_task(name, total=1.0)
                lap = run_lap(
                    config,
                    strategy if teaching else NoviceAlone(experts, strategy.novice, config),
                    teaching=teaching,
                    gamepad=gamepad if teaching else "none",
                    record=out / f"lap{k + 1}_{'teach' if teaching else 'alone'}.mcap" if record else None,
                    progress=lambda done_m, total, t=task: bar.update(t, completed=done_m, total=total),
                )
                bar.update(task, description=f"{name}: {'ok' if lap.success else 'failed'}")
                bar.stop_task(task)
                done.append(lap)
            if done[-1].success:
                break
    return done, strategy


def run(args: argparse.Namespace, config: Config) -> int:
    """The whole session; 0 once it ran (whether the novice made it is in the summary and ``--json``)."""
    from lira_hw.learning.policy_set import save_policy_set
    from tools.plots import plot_laps, plot_offsets
    from tools.teaching.experts import experts_dir, table
    from tools.teaching.laps import OFF_COURSE

    console = Console()
    started = time.monotonic()
    quick = args.quick and args.world == "paper-course"
    overrides: dict[str, Any] = {"sim.world": args.world, **(QUICK if quick else {})}
    if args.gui:
        overrides["sim.gui"] = True
    trained = config.with_overrides(overrides)  # experts: their worlds' layout does not follow --seed
    config = trained if args.seed is None else trained.with_overrides({"sim.seed": args.seed})
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    policies = Path(args.policies) if args.policies else experts_dir(out, args.world)
    strategy_name = args.strategy or config["teach"]["strategy"]
    session = TeachingRecord()

    console.rule("experts")
    experts, session.expert_reports = load_or_train_experts(
        trained,
        policies,
        retrain=args.retrain,
        say=console.print,
        log_dir=None if args.no_record else out / "demonstrations",
        own=not args.policies,
    )
    if session.expert_reports:
        console.print(table(session.expert_reports))

    console.rule(f"teaching a novice with {strategy_name} in the {args.world} (seed {config['sim']['seed']})")
    session.laps, strategy = teach(
        config,
        experts,
        strategy_name,
        out,
        laps=args.laps,
        record=not args.no_record,
        gamepad=args.gamepad,
        console=console,
    )
    save_policy_set(out / "policies", experts, strategy.novice, config)
    from sim.world import world_from_config

    spec, title = world_from_config(config), f"{strategy_name}, seed {config['sim']['seed']}"
    png = plot_laps(spec, session.laps[-2:], out / "trajectory.png", title=title)
    offsets = plot_offsets(
        spec,
        {
            f"lap {i // 2 + 1} {'teaching' if lap.teaching else 'alone'}": lap
            for i, lap in enumerate(session.laps)
        },
        out / "offsets.png",
        limit=OFF_COURSE,
        title=f"{title}: offset from the centre line (dotted: off the course at {OFF_COURSE} m)",
    )
    session.files = {
        "policies": str(out / "policies"),
        "trajectory_png": str(png),
        "offsets_png": str(offsets),
        "logs": ", ".join(str(p) for p in sorted(out.glob("lap*.mcap"))),
    }
    session.wall_time = time.monotonic() - started
    summary = {"world": args.world, "seed": config["sim"]["seed"], **session.summary(strategy_name)}
    console.print(_table(summary))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    return 0


def _table(summary: dict[str, Any]) -> Table:
    t = Table(title="teaching session", show_header=False)
    rows = [
        ("strategy", summary["strategy"]),
        ("novice drove the course alone", "yes" if summary["success"] else "no"),
        ("collisions (novice alone)", summary["collisions"]),
        ("RMS distance to the centre line", f"{summary['rms_distance_m']:.3f} m"),
        ("mean offset from the line (left +)", f"{summary['mean_offset_m']:+.3f} m"),
        ("teaching laps", summary["teaching_laps"]),
        ("labels from the human", summary["labels_human"]),
        ("labels from the experts", summary["labels_expert"]),
        ("labels by source", ", ".join(f"{k} {v}" for k, v in sorted(summary["labels_by_source"].items()))),
        ("queries (ticks asking)", f"{summary['queries']} ({summary['query_ticks']})"),
        ("hand-offs to the human", summary["handoffs"]),
        (
            "the human at the gamepad",
            f"{summary['human_seconds']:.0f} s ({summary['human_control_share']:.1%} of the driving)",
        ),
        (
            "longest hold without progress",
            f"{summary['longest_held_without_progress_s']:.1f} s "
            f"({summary['ticks_held_without_progress']} ticks held 1 s or more without progress)",
        ),
        ("resets (robot lifted back)", summary["resets"]),
        (
            "the user stepped in (ticks)",
            ", ".join(
                f"{r} {n} ({summary['corrected_ticks'][r]})" for r, n in summary["interventions"].items()
            ),
        ),
        ("collisions while teaching", summary["teaching_collisions"]),
        ("wall time", f"{summary['wall_time_s']:.0f} s"),
        *((k.replace("_", " "), v) for k, v in summary["files"].items()),
    ]
    for key, value in rows:
        t.add_row(key, str(value))
    return t
