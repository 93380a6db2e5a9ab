"""``lira-hw bench calibration``: does each policy's confidence predict its mistakes (``tools.calibration``)?

1. Policies: the experts trained by demonstration in their worlds and a novice taught on the
   paper-course (as ``lira-hw sim`` does it, seed ``sim.seed``), or an existing set with ``--policies``.
2. Each policy drives held-out layouts (default seeds 1000 on, never 0-9, which the experiment
   teaches on) in-process with the scripted user watching: each expert its own training world and
   the paper-course, the novice the paper-course. An expert in its own world is judged against its
   own demonstrator, which acts on that expert's view alone (and against the user beside it,
   ``vs_user``); every other lap against the user's command. Speed and steering each have their own
   tolerance (``--speed-tol``, ``--steer-tol``) and their own figures (``speed``, ``steering``).
   Each expert in its own world and the novice also drive each layout pushed: every 8 s the user
   pushes the robot off its path for 0.6-1.6 s (seeded), and the ticks after are judged (an expert
   that drives its own world well is never wrong there undisturbed). An expert's main own-world
   figures are the pushed ones (``undisturbed`` beside them), the novice's the undisturbed ones
   (``pushed`` beside them); the paper-course figures of the experts are undisturbed.
3. Per policy: AUROC of s as a predictor of "wrong", the share of wrong ticks it was confident at,
   of right ticks it was unsure at (for the camera expert also of no-line ticks it was unsure at); for
   the novice also the share of the user's unasked interventions while teaching that came while it was
   confident; the AUROC of s as a warning that the user steps in unasked within 1 s
   (``warning_auroc``, what the person feels); and the view ceiling
   (``tools.calibration.judge.view_ceiling``): how well a function of the policy's view fitted to its
   mistakes on the other layouts tells them on each, the most any confidence of the view could show.
   A table, a reliability plot (PNG) and, with ``--json``, one JSON object. With doubts
   (``learning.doubt_lengthscale_cap``) every policy is judged with the doubt it learnt while the
   novice was taught (``doubt_outcomes``: how many outcomes each holds).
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

from lira_hw.config import Config, choices
from lira_hw.errors import LiraError
from sim.world import SENSOR_WORLDS

QUICK = {"sim.length": 25.0}
HELDOUT_BASE = 1000
EXPERIMENT_SEEDS = 10  # lira-hw experiment teaches its novices on the paper-course seeds below this
LAYOUTS, QUICK_LAYOUTS = 3, 2
PAPER = "paper-course"
TRAINED_IN = SENSOR_WORLDS[PAPER]  # each expert's own training world, as the paper-course's are trained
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
        "--strategy", choices=choices("teach.strategy"), help="teaching strategy (teach.strategy)"
    )
    for what in ("speed", "steer"):
        parser.add_argument(
            f"--{what}-tol",
            type=float,
            metavar="TOL",
            help=f"a tick's {what} is wrong this far off (of the limit; default learning.agree_tol)",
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
    from tools.teaching.session import TeachingRecord, load_or_train_experts, teach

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
    dropped = ("laps", "files", "expert_labels_table1", "wall_time_s")  # teaching_s is the wall time
    teaching = {k: v for k, v in teaching.items() if k not in dropped}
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
    runs: Sequence[tuple[str, Any, str, bool]],
    seeds: Sequence[int],
    config: Config,
    console: Console,
    tols: dict[str, float | None],
) -> dict[tuple[str, str, int, bool], list[Any]]:
    """Every (label, policy, world, pushed) of ``runs`` driven on each seed (pushed with that seed's
    pushes); the ticks by (label, world, seed, pushed). An expert in its own world is judged against
    its demonstrator."""
    from sim.world import world_from_config
    from tools.calibration.judge import judge_lap
    from tools.teaching.pushes import Pushes

    laps: dict[tuple[str, str, int, bool], list[Any]] = {}
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        overall = bar.add_task("judged laps", total=len(runs) * len(seeds))
        for label, policy, world, pushed in runs:
            for seed in seeds:
                spec = world_from_config(config.with_overrides({"sim.world": world, "sim.seed": seed}))
                how = " pushed" if pushed else ""
                lap = bar.add_task(f"{label} on {world} {seed}{how}", total=round(spec.length))
                laps[(label, world, seed, pushed)] = judge_lap(
                    policy,
                    spec,
                    config,
                    progress=lambda done, total, t=lap: bar.update(t, completed=round(done)),
                    demonstrator=label if TRAINED_IN.get(label) == world else None,
                    pushes=Pushes(seed) if pushed else None,
                    **tols,
                )
                bar.remove_task(lap)
                bar.advance(overall)
    return laps


def run(args: argparse.Namespace, config: Config) -> int:
    """Measure and report; 0 once measured, whatever the figures say."""
    from tools.calibration.judge import (
        PUSH,
        figures,
        judged_by_user,
        judged_ticks,
        speed_only,
        steering_only,
        view_ceiling,
        write_ticks,
    )
    from tools.calibration.plot import plot_reliability

    to_stdout = args.json == "-"
    console = Console(stderr=to_stdout)
    if not console.is_terminal:
        console.width = 190  # a log keeps the table on one line per row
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
    missing = [s for s in TRAINED_IN if s not in by_name]
    if missing:
        raise LiraError(f"the policy set has no {' or '.join(missing)} expert")
    own = [(name, by_name[name], world) for name, world in TRAINED_IN.items()]
    own.append(("novice", novice, PAPER))
    paper = [(name, by_name[name], PAPER, False) for name in TRAINED_IN]
    runs = [*((*r, False) for r in own), *paper, *((*r, True) for r in own)]  # pushed in its own world too
    console.rule(f"judging on held-out layouts {', '.join(map(str, seeds))}")
    judge_started = time.monotonic()
    tols = {"speed_tol": args.speed_tol, "steer_tol": args.steer_tol}
    laps = judged(runs, seeds, config, console, tols)
    layouts: dict[tuple[str, str, bool], list[Any]] = {}
    for (label, world, _, pushed), samples in laps.items():
        layouts.setdefault((label, world, pushed), []).append(samples)
    ticks = {key: [t for lap in group for t in lap] for key, group in layouts.items()}
    stages["judging_s"] = time.monotonic() - judge_started
    theta = float(config["learning"]["theta"])
    measured = {
        key: figures(samples, theta)
        | {
            "view_ceiling_auroc": view_ceiling(layouts[key]),
            "steering": _headline(figures(steering_only(samples), theta))
            | {"view_ceiling_auroc": view_ceiling([steering_only(lap) for lap in layouts[key]])},
            "speed": _headline(figures(speed_only(samples), theta))
            | {"view_ceiling_auroc": view_ceiling([speed_only(lap) for lap in layouts[key]])},
            "judged_against": "demonstrator" if TRAINED_IN.get(key[0]) == key[1] else "user",
        }
        for key, samples in ticks.items()
    }
    novice_key = ("novice", PAPER)
    policies: dict[str, Any] = {
        "novice": {
            "world": PAPER,
            "laps": "undisturbed",
            **measured[(*novice_key, False)],
            "pushed": measured[(*novice_key, True)],
        }
    }
    for name, world in TRAINED_IN.items():
        by_user = {
            pushed: _headline(figures(judged_by_user(ticks[(name, world, pushed)]), theta))
            for pushed in (False, True)
        }
        own_world = {pushed: measured[(name, world, pushed)] for pushed in (False, True)}
        policies[name] = {  # vs_demonstrator: the main figures' headline, as earlier reports had it
            "world": world,
            "laps": "pushed",
            **own_world[True],
            "vs_demonstrator": _headline(own_world[True]),
            "vs_user": by_user[True],
            "undisturbed": own_world[False]
            | {"vs_demonstrator": _headline(own_world[False]), "vs_user": by_user[False]},
            "paper_course": measured[(name, PAPER, False)],
        }
    png = plot_reliability(
        {
            f"{label} on {world}{', pushed' if pushed else ''}": judged_ticks(samples)
            for (label, world, pushed), samples in sorted(ticks.items())
        },
        out / "calibration.png",
        theta,
    )
    csv_path = write_ticks(out / "ticks.csv", laps)
    result = {
        "policies": policies,
        "unasked_while_confident": unasked_while_confident(teaching),
        "theta": theta,
        "agree_tol": float(config["learning"]["agree_tol"]),
        "seeds": seeds,
        "course_length_m": config["sim"]["length"] or None,
        "novice_points": int(novice.size),
        "expert_points": {e.name: int(e.size) for e in experts},
        "doubt_outcomes": {p.name: p.doubt.n if p.doubt else None for p in (*experts, novice)},
        "teaching": teaching,
        "plot": str(png),
        "ticks_csv": str(csv_path),
        "laps": [
            {
                "policy": label,
                "world": world,
                "seed": seed,
                "pushed": pushed,
                "ticks": len(samples),
                "push_ticks": sum(t.driver == PUSH for t in samples),
                "reached_m": round(max((t.progress for t in samples), default=0.0), 1),
                **_offsets(samples),
                "user_drove_ticks": sum(t.driver.startswith("user") for t in samples),
            }
            for (label, world, seed, pushed), samples in laps.items()
        ],
        **{k: round(v, 1) for k, v in stages.items()},
        "wall_time_s": round(time.monotonic() - started, 1),
    }
    console.print(_table(result))
    console.print(f"reliability plot: {png}; every tick: {csv_path}")
    text = json.dumps(result, indent=1) + "\n"
    if to_stdout:
        sys.stdout.write(text)
    elif args.json:
        Path(args.json).write_text(text)
        console.print(f"JSON: {args.json}")
    return 0


def _offsets(samples: Sequence[Any]) -> dict[str, float | None]:
    """Where the lap ran beside the centre line: its mean signed offset (left positive) and RMS [m].
    A mean far from 0 is a policy that holds one side, as a novice taught only swerves to one side."""
    from tools.teaching.laps import rms

    d = [t.distance for t in samples]
    if not d:
        return {"mean_offset_m": None, "rms_offset_m": None}
    return {"mean_offset_m": round(sum(d) / len(d), 3), "rms_offset_m": round(rms(d), 3)}


def _headline(f: dict[str, Any]) -> dict[str, Any]:
    """The figures that change with what counts as wrong (the breakdown of "wrong" is the user's)."""
    keys = ("auroc", "auroc_interval", "warning_auroc", "confident_when_wrong", "unsure_when_right")
    keys += ("wrong_rate", "ticks", "wrong_ticks", "wrong_runs", "unsure_when_no_line")
    return {k: f[k] for k in (*keys, "right_ticks", "s_median", "s_p95")}


def _fraction(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def _with_interval(f: dict[str, Any]) -> str:
    """The AUROC and, in brackets, where another run as long could put it (``auroc_interval``)."""
    interval = f.get("auroc_interval")
    bounds = f" ({interval[0]:.2f}-{interval[1]:.2f})" if interval else ""
    return _fraction(f["auroc"]) + bounds


def _why(f: dict[str, Any]) -> str:
    """Why ticks were wrong: shares of the wrong ticks with the linear or the angular velocity off, and
    with a collision ahead (a tick may count under several)."""
    n = f["wrong_ticks"]
    if "collision_ticks" not in f or not n:
        return "-"
    keys = ("wrong_linear_ticks", "wrong_angular_ticks", "collision_ticks")
    return "/".join(f"{f[k] / n:.2f}" for k in keys)


def _rows(world: str, laps: str, f: dict[str, Any]) -> list[tuple[str, str, str, dict[str, Any]]]:
    """Table rows of one set of figures: wrong against its reference, steering only, speed only, and for
    a lap judged against a demonstrator wrong against the user."""
    rows = [(world, laps, f["judged_against"], f), (world, laps, "steering", f["steering"])]
    rows.append((world, laps, "speed", f["speed"]))
    if "vs_user" in f:
        rows.append((world, laps, "user", f["vs_user"]))
    return rows


def _table(result: dict[str, Any]) -> Table:
    t = Table(title=f"calibration (theta {result['theta']}, agree_tol {result['agree_tol']})")
    for col in ("policy", "world", "laps", "wrong\nagainst"):
        t.add_column(col, no_wrap=True)
    columns = ("ticks", "wrong\n(runs)", "lin/ang/hit", "AUROC\n(90 %)", "warn\nAUROC", "view\nceiling")
    columns += ("conf.|\nwrong", "unsure|\nright", "unsure|\nno line", "taught\nwrong|wrong", "s p50 / p95")
    for col in columns:  # each figure whole on one line, the headers on two
        t.add_column(col, justify="right", no_wrap=True)
    for name, entry in result["policies"].items():
        world = entry["world"].replace(PAPER, "paper")
        other = "undisturbed" if entry["laps"] == "pushed" else "pushed"
        rows = [*_rows(world, entry["laps"], entry), *_rows(world, other, entry[other])]
        if "paper_course" in entry:
            rows += _rows("paper", "undisturbed", entry["paper_course"])
        for world, laps, judge, f in rows:
            t.add_row(
                name,
                world,
                laps,
                judge,
                str(f["ticks"]),
                f"{_fraction(f['wrong_rate'])} ({f['wrong_runs']})",
                _why(f),
                _with_interval(f),
                _fraction(f.get("warning_auroc")),
                _fraction(f.get("view_ceiling_auroc")),
                _fraction(f["confident_when_wrong"]),
                _fraction(f["unsure_when_right"]),
                _fraction(f.get("unsure_when_no_line")) if name == "camera" else "",
                _fraction(f.get("taught_wrong_when_wrong")),
                f"{f['s_median']:.2g} / {f['s_p95']:.2g}" if f["ticks"] else "-",
            )
    share = _fraction(result["unasked_while_confident"])
    sides = ", ".join(
        f"{lap['mean_offset_m']:+.2f}"
        for lap in result["laps"]
        if lap["policy"] == "novice" and not lap["pushed"] and lap["mean_offset_m"] is not None
    )
    t.caption = (
        f"the user's unasked interventions while the novice was confident: {share}; the novice's mean "
        f"offset from the line on each layout (left +): {sides or '-'} m"
    )
    return t
