"""The experiment's report: Table I, Fig. 6, Table II, held-out layouts, the user's interventions and
effort, as Markdown, CSV and plots, from the kept run records (``tools.experiment.command``).

One report per teaching world: ``results.md`` for the paper-course (Sect. IV-A), ``corridor.md`` for
the corridor (Sect. IV-B), each with the paper's figures beside ours where the paper has them.
"""

from __future__ import annotations

import csv
import dataclasses
import statistics
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from lira_hw.config import Config
from tools.experiment.effort import EFFORT_HEADER, effort_table

LABEL_SOURCES = ("human", "expert:lidar", "expert:camera", "average")
REASONS = ("asked", "safety", "stall")  # why the scripted user stepped in (sim.gamepad)
# The paper's figures, shown beside ours: Table I (simulation and real world), Table II (simulation),
# and the labels LIRA needed in the real corridor (Sect. IV-B; the baselines were not run there).
PAPER_TABLE1 = {"lidar": 350, "camera": 455}
PAPER_TABLE1_REAL = {"lidar": 406, "camera": 378}
PAPER_CORRIDOR_LABELS = {"lira": (344, 64)}  # human, expert
PAPER_TABLE2 = {"no-expert": (0.23, 0.29, 0.33), "averaging": (0.22, 0.28, 0.43), "lira": (0.18, 0.23, 0.28)}
PAPER_NAMES = {"no-expert": "No Expert", "averaging": "Expert Averaging", "lira": "LIRA"}
EXPERT_NAMES = {"lidar": "LidExpert", "camera": "CamExpert"}


def lap_to_json(lap: Any) -> dict[str, Any]:
    """A lap with its ticks, compactly, so the trajectory plot can be drawn from a kept run."""
    from tools.teaching.laps import TickRecord

    fields = [f.name for f in dataclasses.fields(TickRecord)]
    return {
        "teaching": lap.teaching,
        "collisions": lap.collisions,
        "finished": lap.finished,
        "course_length": lap.course_length,
        "wall_time": lap.wall_time,
        "resets": lap.resets,
        "fields": fields,
        "ticks": [[getattr(t, f) for f in fields] for t in lap.ticks],
    }


def lap_from_json(data: Mapping[str, Any]) -> Any:
    """The ``tools.teaching.laps.Lap`` that ``lap_to_json`` kept."""
    from tools.teaching.laps import Lap, TickRecord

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
            str(PAPER_TABLE1_REAL.get(r["sensor"], "")),
            "yes" if r["success"] else "no",
        ]
        for r in experts
    ]


def _named(groups: Mapping[str, Any]) -> dict[str, Any]:
    """``groups`` keyed by the paper's names of the strategies."""
    return {PAPER_NAMES.get(s, s): g for s, g in groups.items()}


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
                _fmt3(_stats(_side_held(h) for h in laps), 2),
            ]
        )
    return rows


def _side_held(heldout: Mapping[str, Any]) -> float | None:
    """How far to one side of the line a held-out lap kept on average: its mean offset's size [m]
    (None for a lap kept without its ticks)."""
    return abs(lap_from_json(heldout["lap"]).mean_offset) if "lap" in heldout else None


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


T1_HEADER = (
    "Expert",
    "trained in",
    "labels (ours)",
    "labels (paper, sim)",
    "labels (paper, real world)",
    "drives its world alone",
)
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
HO_HEADER = (
    "Strategy",
    "success",
    "finished",
    "collisions",
    "RMS min / mean / max [m]",
    "side held (mean offset, unsigned) min / mean / max [m]",
)


def report_files(out: Path, world: str) -> dict[str, Path]:
    """Where a world's report goes: the paper-course's as ``results.*``, another's named after it."""
    if world == "paper-course":
        md, stem, prefix = "results.md", "results", ""
    else:
        md, stem, prefix = f"{world}.md", world, f"{world}_"
    return {
        "results_md": out / md,
        "results_csv": out / f"{stem}.csv",
        "human_labels_png": out / f"{prefix}human_labels.png",
        "effort_png": out / f"{prefix}effort.png",
        "offsets_png": out / f"{prefix}offsets.png",
        "trajectories_png": out / f"{prefix}trajectories.png",
    }


def write_results(
    out: Path,
    config: Config,
    experts: Sequence[Mapping[str, Any]],
    runs: Sequence[Mapping[str, Any]],
    strategies: Sequence[str],
) -> dict[str, Path]:
    """The report of the world of ``config`` (Markdown, CSV, the Fig. 6 box plot, the effort, offset
    and trajectory plots); their paths."""
    from sim.world import world_from_config
    from tools.experiment.effort import plot_effort
    from tools.plots import plot_label_boxes, plot_laps, plot_offsets
    from tools.teaching.laps import OFF_COURSE

    world = config["sim"]["world"]
    groups = by_strategy(runs, strategies)
    files = report_files(out, world)
    names = _named(groups)
    plot_label_boxes({n: [r["labels_human"] for r in g] for n, g in names.items()}, files["human_labels_png"])
    plot_effort(names, files["effort_png"])
    first = min(r["seed"] for r in runs) if runs else 0
    shown = {n: lap_from_json(r["final_lap"]) for n, g in names.items() for r in g if r["seed"] == first}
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
    files["results_md"].write_text(report_md(world, experts, groups, runs, files))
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
    "handoffs",
    "human_seconds",
    "human_control_share",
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


STUCK_HEADER = (
    "Strategy",
    "longest hold without progress [s] (max over runs)",
    "ticks held without progress",
    "resets (lifted back onto the course)",
)


def stuck_table(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows: whether the scripted user got stuck (held the gamepad without the robot getting further),
    per strategy over its runs' teaching laps: a check on the instrument, not on the strategy."""
    return [
        [
            PAPER_NAMES.get(s, s),
            f"{max((run.get('longest_held_without_progress_s', 0.0) for run in runs), default=0.0):.1f}",
            str(sum(run.get("ticks_held_without_progress", 0) for run in runs)),
            str(sum(run.get("resets", 0) for run in runs)),
        ]
        for s, runs in groups.items()
    ]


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


CL_HEADER = (
    "Strategy",
    "human labels min / mean / max",
    "expert labels min / mean / max",
    "human labels (paper, real corridor)",
    "expert labels (paper, real corridor)",
)


def corridor_labels(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows: the labels each strategy needed in the corridor, beside the paper's real-world LIRA run."""
    rows = []
    for s, runs in groups.items():
        paper = PAPER_CORRIDOR_LABELS.get(s)
        rows.append(
            [
                PAPER_NAMES.get(s, s),
                _fmt3(_stats(r["labels_human"] for r in runs), 1),
                _fmt3(_stats(r["labels_expert"] for r in runs), 1),
                *((str(paper[0]), str(paper[1])) if paper else ("not run", "not run")),
            ]
        )
    return rows


def corridor_findings(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[str]:
    """LIRA's labels in the simulated corridor against the paper's 344 human and 64 expert labels."""
    runs = groups.get("lira") or []
    if not runs:
        return []
    human = statistics.fmean(r["labels_human"] for r in runs)
    expert = statistics.fmean(r["labels_expert"] for r in runs)
    ok = sum(r["success"] for r in runs)
    paper_human, paper_expert = PAPER_CORRIDOR_LABELS["lira"]
    return [
        f"- LIRA in the corridor: mean {_num(human)} human and {_num(expert)} expert labels "
        f"(the paper's one real run: {paper_human} and {paper_expert}; ours / paper "
        f"{human / paper_human:.2f} and {expert / paper_expert:.2f}); its novice drove the corridor "
        f"alone on {ok} of {len(runs)} seeds."
    ]


def _intro(world: str, length: float, seeds: Sequence[int], groups: Mapping[str, Any], csv_name: str) -> str:
    """What the report is about: the world, its seeds and strategies, and how it was made."""
    if world == "corridor":
        what = (
            f"The corridor of {length:.0f} m (the paper's real-world test, Sect. IV-B: a white line along "
            "the middle of a corridor, three white obstacles on the line). Walls 1 m either side of the "
            "line, a dark floor, two seeded bends (`sim/world.py` says why). The LiDAR expert trained in "
            "the open forest, the camera expert in the same corridor without obstacles (`corridor-empty`); "
            "neither saw the corridor's walls together with obstacles, and the LiDAR expert no walls at all"
        )
    else:
        what = f"Paper-course of {length:.0f} m (the paper: 120 m, 21 obstacles on the line)"
    return (
        f"{what}; course seeds {', '.join(map(str, seeds))}; strategies {', '.join(groups)}. Each novice is "
        "taught by the scripted teacher until it drives the course alone without a collision (or the "
        f"teaching-lap limit is reached). Produced by `lira-hw experiment`; per-run figures in `{csv_name}`."
    )


def report_md(
    world: str,
    experts: Sequence[Mapping[str, Any]],
    groups: Mapping[str, Sequence[Mapping[str, Any]]],
    runs: Sequence[Mapping],
    files: Mapping[str, Path],
) -> str:
    """The report of one teaching world as Markdown; plots referred to by their names in ``files``."""
    seeds = sorted({r["seed"] for r in runs})
    length = runs[0]["final_lap"]["course_length"] if runs else 0.0
    heldout = sorted({h["seed"] for r in runs for h in r["heldout"]})
    png = {k: v.name for k, v in files.items()}
    corridor = world == "corridor"
    title = (
        "# LIRA in simulation: the paper's corridor (Sect. IV-B)"
        if corridor
        else "# LIRA in simulation: the paper's experiments reproduced"
    )
    labels_part = (
        [
            "The paper ran only LIRA in the real corridor, once: 344 human and 64 expert labels.",
            markdown_table(CL_HEADER, corridor_labels(groups)),
            "Per seed and with queries and teaching laps:",
        ]
        if corridor
        else [
            "The paper shows these only as a box plot (no numbers), so there is no paper column; "
            f"its finding is that LIRA needs the fewest human labels. Box plot: `{png['human_labels_png']}`."
        ]
    )
    return (
        "\n\n".join(
            [
                title,
                _intro(world, length, seeds, groups, png["results_csv"]),
                "## Findings",
                "\n".join([*findings(groups), *(corridor_findings(groups) if corridor else [])]),
                "## Table I: labels the experts needed to drive their training world alone",
                markdown_table(T1_HEADER, table1(experts)),
                "## Fig. 6: labels given while teaching the novice",
                *labels_part,
                markdown_table(F6_HEADER, fig6(groups)),
                f"![human labels per strategy]({png['human_labels_png']})",
                "## Table II: RMS distance to the centre line of each learned policy driving alone",
                "The final novice-alone lap of each run (the lap that ended teaching)"
                + (
                    " (the paper's figures are from its simulation; it gives none for the corridor)."
                    if corridor
                    else "."
                ),
                markdown_table(T2_HEADER, table2(groups)),
                "## Held-out courses: the learned policies on layouts never taught",
                f"Each learned novice drives the {world} alone on seeds "
                f"{', '.join(map(str, heldout)) or 'none'} (not in the paper).",
                markdown_table(HO_HEADER, heldout_table(groups)),
                "## The person's effort",
                "Per run, summed over its teaching laps (mean, and min-max over seeds): how often control "
                "passed to the person (hand-offs), how long the person held the gamepad, the share of the "
                "driving under the person's control, the robot's queries and the human labels. A person who "
                "takes the gamepad forty times for a few ticks each is worse off than one who takes it four "
                "times for the same labels.",
                markdown_table(EFFORT_HEADER, effort_table(_named(groups))),
                f"![cumulative human labels and hand-offs against the distance taught]({png['effort_png']})",
                "## Who stepped in, and why",
                "The scripted user (`sim/gamepad.py`) answers every query, steps in unasked only for "
                "safety (a collision predicted within its horizon, the robot off the course) or a stall, "
                "and is the same user, with the same parameters, for every strategy. Interventions are "
                "counted over all teaching laps of all seeds; each holds blue for the ticks shown, and "
                "every tick it holds blue is a human label.",
                markdown_table(IV_HEADER, interventions_table(groups)),
                "Who was driving each time the user stepped in unasked (the source of the teach node's "
                "last decision before it did): a confident novice, an expert LIRA chose, the experts' "
                "average, or other (the robot creeping while it asked, or no decision yet).",
                markdown_table(UO_HEADER, unasked_table(groups)),
                "Did the user ever get stuck? The longest time it held the gamepad without the robot "
                "getting 5 cm further along the course, the ticks it held a second or more without "
                "progress, and the times it lifted the robot back onto its path after "
                "`teacher.reset_after` s (a reset teaches nothing and fails the lap).",
                markdown_table(STUCK_HEADER, stuck_table(groups)),
                f"## Offsets from the centre line (seed {seeds[0] if seeds else '-'})",
                "Each strategy's final lap alone: the offset against the distance along the course, "
                "obstacles as bands where they stand"
                + (", the walls as grey bands" if corridor else "")
                + ", each tick coloured by who drove.",
                f"![offset from the centre line along the course]({png['offsets_png']})",
                f"## Trajectories (seed {seeds[0] if seeds else '-'})",
                "The same laps over the course, obstacles to scale.",
                f"![the learned novices alone]({png['trajectories_png']})",
                "## Wall time",
                "\n".join(timing_lines(runs)),
            ]
        )
        + "\n"
    )


def print_tables(
    console: Console, experts: Sequence[Mapping], groups: Mapping[str, Sequence[Mapping]], title: str = ""
) -> None:
    """The three tables, the held-out one, the user's interventions and effort on the terminal (each
    title prefixed with ``title``, the user's name, when given)."""
    for name, header, rows in (
        ("Table I: expert training labels", T1_HEADER, table1(experts)),
        ("Fig. 6: labels while teaching", F6_HEADER, fig6(groups)),
        ("Table II: RMS distance to the centre line", T2_HEADER, table2(groups)),
        ("held-out courses", HO_HEADER, heldout_table(groups)),
        ("the user stepped in", IV_HEADER, interventions_table(groups)),
        ("who drove when the user stepped in unasked", UO_HEADER, unasked_table(groups)),
        ("held without progress", STUCK_HEADER, stuck_table(groups)),
        ("the person's effort", EFFORT_HEADER, effort_table(_named(groups))),
    ):
        t = Table(*header, title=f"{title}: {name}" if title else name)
        for row in rows:
            t.add_row(*row)
        console.print(t)
