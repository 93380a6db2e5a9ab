"""``lira-hw bench calibration``: does each policy's confidence predict its mistakes (``tools.calibration``)?

1. Policies: the experts trained by demonstration in their worlds and a novice taught on the
   paper-course (as ``lira-hw sim`` does it, seed ``sim.seed``), or an existing set with ``--policies``.
2. Each policy drives held-out layouts (default seeds 1000 on, never 0-9, which the experiment
   teaches on) in-process with the scripted user watching: each expert its own training world and
   the paper-course, the novice the paper-course. Every tick is judged against the user's command.
3. Per policy: AUROC of s as a predictor of "wrong", the share of wrong ticks it was confident at,
   of right ticks it was unsure at (for the camera expert also of no-line ticks it was unsure at); for
   the novice also the share of the user's unasked interventions while teaching that came while it was
   confident. A table, a reliability plot (PNG) and, with ``--json``, one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from lira_hw.config import Config
from lira_hw.errors import LiraError
from tools.expert_training import SENSOR_WORLDS

QUICK = {"sim.length": 25.0}
HELDOUT_BASE = 1000
EXPERIMENT_SEEDS = 10  # lira-hw experiment teaches its novices on the paper-course seeds below this
LAYOUTS, QUICK_LAYOUTS = 3, 2
PAPER = "paper-course"
TEACHING = "teaching.json"  # the teaching summary kept beside a set this bench taught


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``lira-hw bench calibration`` (``--json [FILE]`` comes from ``lira-hw bench``)."""
    parser.add_argument("--quick", action="store_true", help="the 25 m worlds and 2 layouts: a few minutes")
    parser.add_argument(
        "--policies",
        metavar="DIR",
        help="measure this policy set (experts and a taught novice) instead of training and teaching",
    )
    parser.add_argument(
        "--experts", metavar="DIR", help="take the experts of this set (no training) and teach a new novice"
    )
    parser.add_argument(
        "--layouts",
        type=int,
        help=f"layouts per world, seeds {HELDOUT_BASE} on (default {LAYOUTS}, --quick {QUICK_LAYOUTS})",
    )
    parser.add_argument("--seeds", type=int, nargs="+", metavar="S", help="the held-out layout seeds")
    parser.add_argument("--out", metavar="DIR", default="runs/calibration", help="where policies, PNG go")
    parser.add_argument("--laps", type=int, default=8, help="teaching laps at most (default 8)")
    parser.add_argument(
        "--strategy", choices=("lira", "no-expert", "averaging"), help="teaching strategy (teach.strategy)"
    )


def held_out_seeds(args: argparse.Namespace, config: Config) -> list[int]:
    """The layouts to judge on: ``--seeds``, or ``--layouts`` of them from 1000; never the taught seed."""
    if args.seeds:
        seeds = list(dict.fromkeys(args.seeds))
    else:
        count = args.layouts if args.layouts is not None else (QUICK_LAYOUTS if args.quick else LAYOUTS)
        if count < 1:
            raise LiraError(f"--layouts must be at least 1, got {count}")
        seeds = [HELDOUT_BASE + i for i in range(count)]
    taught = int(config["sim"]["seed"])
    if taught in seeds:
        raise LiraError(f"--seeds: {taught} is the layout taught on (sim.seed), not a held-out one")
    if any(s < 0 for s in seeds):
        raise LiraError(f"--seeds must be non-negative, got {seeds}")
    return seeds


def prepared_policies(
    args: argparse.Namespace, config: Config, out: Path, console: Console
) -> tuple[list[Any], Any, dict[str, Any] | None, dict[str, float]]:
    """(experts, novice, teaching summary or None, seconds per stage): the set of ``--policies``; else
    the experts of ``--experts`` or trained now, and a novice taught now."""
    from lira_hw.learning.policy_set import load_policy_set, save_policy_set
    from tools.sim_teaching import TeachingRecord, load_or_train_experts, teach

    if args.policies and args.experts:
        raise LiraError("--policies measures a set as it is, --experts teaches a new novice: give one")
    if args.policies:
        where = Path(args.policies)
        policies = load_policy_set(where, config)
        kept = where / TEACHING
        teaching = json.loads(kept.read_text()) if kept.exists() else None
        console.print(f"measuring the policy set {where} (novice of {policies.novice.size} points)")
        return policies.experts, policies.novice, teaching, {}
    stages: dict[str, float] = {}
    started = time.monotonic()
    if args.experts:
        experts = load_policy_set(Path(args.experts), config).experts
        console.print(f"experts loaded from {args.experts}")
    else:
        console.rule("experts: trained by demonstration in their worlds")
        experts, _ = load_or_train_experts(config, out / "experts", retrain=True, say=console.print)
        stages["training_s"] = time.monotonic() - started
    strategy_name = args.strategy or config["teach"]["strategy"]
    console.rule(f"novice: taught with {strategy_name} on the {PAPER} (seed {config['sim']['seed']})")
    started = time.monotonic()
    laps, strategy = teach(
        config.with_overrides({"sim.world": PAPER}),
        experts,
        strategy_name,
        out / "teaching",
        laps=args.laps,
        record=False,
        console=console,
    )
    stages["teaching_s"] = time.monotonic() - started
    teaching = TeachingRecord(laps=laps).summary(strategy_name)
    teaching = {k: v for k, v in teaching.items() if k not in ("laps", "files", "expert_labels_table1")}
    where = save_policy_set(out / "policies", experts, strategy.novice, config)
    (where / TEACHING).write_text(json.dumps(teaching, indent=1) + "\n")
    return experts, strategy.novice, teaching, stages


def unasked_while_confident(teaching: dict[str, Any] | None) -> float | None:
    """Share of the user's unasked interventions while teaching that came while the novice drove
    (so was confident); None without a teaching summary or with no unasked intervention."""
    over = (teaching or {}).get("unasked_over") or {}
    total = sum(over.values())
    return over.get("novice", 0) / total if total else None


def judged(
    runs: Sequence[tuple[str, Any, str]], seeds: Sequence[int], config: Config, console: Console
) -> dict[tuple[str, str], list[Any]]:
    """Every (label, policy, world) of ``runs`` driven on each seed; the ticks by (label, world). An
    expert in its own world is also judged against its demonstrator."""
    from sim.world import world_from_config
    from tools.calibration import judge_lap

    ticks: dict[tuple[str, str], list[Any]] = {}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        overall = bar.add_task("judged laps", total=len(runs) * len(seeds))
        for label, policy, world in runs:
            for seed in seeds:
                spec = world_from_config(config.with_overrides({"sim.world": world, "sim.seed": seed}))
                lap = bar.add_task(f"{label} on {world} {seed}", total=round(spec.length))
                ticks.setdefault((label, world), []).extend(
                    judge_lap(
                        policy,
                        spec,
                        config,
                        progress=lambda done, total, t=lap: bar.update(t, completed=round(done)),
                        demonstrator=label if SENSOR_WORLDS.get(label) == world else None,
                    )
                )
                bar.remove_task(lap)
                bar.advance(overall)
    return ticks


def run(args: argparse.Namespace, config: Config) -> int:
    """Measure and report; 0 once measured, whatever the figures say."""
    from tools.calibration import figures, judged_by_demonstrator
    from tools.plots import plot_reliability

    to_stdout = args.json == "-"
    console = Console(stderr=to_stdout)
    if not console.is_terminal:
        console.width = 120  # a log keeps the table on one line per row
    started = time.monotonic()
    if args.quick:
        config = config.with_overrides(QUICK)
    seeds = held_out_seeds(args, config)
    taught = [s for s in seeds if s < EXPERIMENT_SEEDS]
    if taught:
        console.print(f"[yellow]seeds {taught}: `lira-hw experiment` teaches on seeds 0-9 (not held out)[/]")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    experts, novice, teaching, stages = prepared_policies(args, config, out, console)
    by_name = {e.name: e for e in experts}
    missing = [s for s in SENSOR_WORLDS if s not in by_name]
    if missing:
        raise LiraError(f"the policy set has no {' or '.join(missing)} expert")
    runs = [(name, by_name[name], world) for name, world in SENSOR_WORLDS.items()]
    runs += [(name, by_name[name], PAPER) for name in SENSOR_WORLDS]
    runs.append(("novice", novice, PAPER))
    console.rule(f"judging on held-out layouts {', '.join(map(str, seeds))}")
    judge_started = time.monotonic()
    ticks = judged(runs, seeds, config, console)
    stages["judging_s"] = time.monotonic() - judge_started
    theta = float(config["learning"]["theta"])
    measured = {key: figures(samples, theta) for key, samples in ticks.items()}
    policies: dict[str, Any] = {"novice": {"world": PAPER, **measured[("novice", PAPER)]}}
    for name, world in SENSOR_WORLDS.items():
        policies[name] = {
            "world": world,
            **measured[(name, world)],
            "paper_course": measured[(name, PAPER)],
            "vs_demonstrator": figures(judged_by_demonstrator(ticks[(name, world)]), theta),
        }
    png = plot_reliability(
        {f"{label} on {world}": samples for (label, world), samples in sorted(ticks.items())},
        out / "calibration.png",
        theta,
    )
    result = {
        "policies": policies,
        "unasked_while_confident": unasked_while_confident(teaching),
        "theta": theta,
        "agree_tol": float(config["learning"]["agree_tol"]),
        "seeds": seeds,
        "course_length_m": config["sim"]["length"] or None,
        "novice_points": int(novice.size),
        "expert_points": {e.name: int(e.size) for e in experts},
        "teaching": teaching,
        "plot": str(png),
        **{k: round(v, 1) for k, v in stages.items()},
        "wall_time_s": round(time.monotonic() - started, 1),
    }
    console.print(_table(result))
    console.print(f"reliability plot: {png}")
    text = json.dumps(result, indent=1) + "\n"
    if to_stdout:
        sys.stdout.write(text)
    elif args.json:
        Path(args.json).write_text(text)
        console.print(f"JSON: {args.json}")
    return 0


def _fraction(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _table(result: dict[str, Any]) -> Table:
    t = Table(title=f"calibration (theta {result['theta']}, agree_tol {result['agree_tol']})")
    t.add_column("policy")
    t.add_column("world")
    for col in ("ticks", "wrong", "AUROC", "conf.|wrong", "unsure|right", "unsure|no line", "s p50 / p95"):
        t.add_column(col, justify="right")
    for name, entry in result["policies"].items():
        rows = [(entry["world"].replace(PAPER, "paper"), entry)]
        if "vs_demonstrator" in entry:
            rows.append((f"{entry['world']}, vs its demonstrator", entry["vs_demonstrator"]))
        if "paper_course" in entry:
            rows.append(("paper", entry["paper_course"]))
        for world, f in rows:
            t.add_row(
                name,
                world,
                str(f["ticks"]),
                _fraction(f["wrong_rate"]),
                _fraction(f["auroc"]),
                _fraction(f["confident_when_wrong"]),
                _fraction(f["unsure_when_right"]),
                _fraction(f["unsure_when_no_line"]) if name == "camera" else "",
                f"{f['s_median']:.2g} / {f['s_p95']:.2g}" if f["ticks"] else "-",
            )
    share = _fraction(result["unasked_while_confident"])
    t.caption = f"the user's unasked interventions while the novice was confident: {share}"
    return t
