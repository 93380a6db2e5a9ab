"""How much the experiment's findings depend on the user: the same strategies and seeds taught by
other scripted users (``lira-hw experiment --sweep teacher.KEY=VALUE``), side by side.

For each user: per strategy how many novices drove alone, the human labels, hand-offs and seconds
at the gamepad, and the RMS distance to the centre line; then, computed, the order of the strategies
by human labels and by RMS, and whether each other user's order is the first user's.
"""

from __future__ import annotations

import re
import statistics
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from tools.experiment.effort import spread
from tools.experiment.reports import PAPER_NAMES, by_strategy, markdown_table, report_files

SENS_HEADER = (
    "User",
    "Strategy",
    "drove alone",
    "human labels",
    "expert labels",
    "hand-offs",
    "seconds at the gamepad",
    "RMS [m] (runs that drove alone)",
)


def _rms(runs: Sequence[Mapping[str, Any]]) -> list[float]:
    """RMS distances of the runs that drove alone (all runs' when none did)."""
    alone = [r["rms_distance_m"] for r in runs if r["success"]]
    return alone or [r["rms_distance_m"] for r in runs]


def sensitivity_rows(users: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]]) -> list[list[str]]:
    """Rows: each user's strategies with their outcome, labels, effort and RMS (mean (min-max))."""
    rows = []
    for user, groups in users.items():
        for s, runs in groups.items():
            rows.append(
                [
                    user,
                    PAPER_NAMES.get(s, s),
                    f"{sum(r['success'] for r in runs)}/{len(runs)}",
                    spread(r["labels_human"] for r in runs),
                    spread(r["labels_expert"] for r in runs),
                    spread(r.get("handoffs") for r in runs),
                    spread(r.get("human_seconds") for r in runs),
                    spread(_rms(runs), "{:.3f}"),
                ]
            )
    return rows


def ordering(groups: Mapping[str, Sequence[Mapping[str, Any]]], measure: str) -> list[tuple[str, float]]:
    """The strategies from the least to the most of ``measure`` ("labels_human" or "rms"), with means."""
    means = {
        s: statistics.fmean(_rms(runs) if measure == "rms" else [r[measure] for r in runs])
        for s, runs in groups.items()
        if runs
    }
    return sorted(means.items(), key=lambda kv: kv[1])


def _order_text(order: Sequence[tuple[str, float]], digits: int) -> str:
    return " < ".join(f"{PAPER_NAMES.get(s, s)} {m:.{digits}f}" for s, m in order)


def sensitivity_findings(users: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]]) -> list[str]:
    """A line per user: its order of the strategies by human labels and by RMS, whether LIRA comes
    first, and (after the first user) whether the order is the first user's."""
    lines = []
    first: dict[str, list[str]] = {}
    for i, (user, groups) in enumerate(users.items()):
        parts = []
        for measure, what, digits in (("labels_human", "human labels", 0), ("rms", "RMS", 3)):
            order = ordering(groups, measure)
            names = [s for s, _ in order]
            text = f"{what} {_order_text(order, digits)}"
            if names and names[0] == "lira":
                text += " (LIRA least)"
            elif names:
                text += f" (LIRA not least: {PAPER_NAMES.get(names[0], names[0])} is)"
            if i == 0:
                first[measure] = names
            else:
                holds = "yes" if names == first[measure] else "no"
                text += f"; the {next(iter(users))}'s order holds: **{holds}**"
            parts.append(text)
        lines.append(f"- {user}: " + "; ".join(parts) + ".")
    return lines


def user_dir(name: str) -> str:
    """A user's name as a folder name: "default-user", "teacher.reaction=0.8"."""
    return re.sub(r"[^A-Za-z0-9._=-]+", "-", name)


def report_name(world: str) -> str:
    """The file name of a world's Markdown report."""
    return report_files(Path(), world)["results_md"].name


def _intro(world: str, strategies: Sequence[str], seeds: Sequence[int], length: float, users: int) -> str:
    """What was compared, and what the users' settings mean."""
    return (
        f"The same strategies ({', '.join(strategies)}) on the same seeds ({', '.join(map(str, seeds))}) "
        f"of the {length:.0f} m {world}, each taught by {users} scripted users with the same experts. "
        "A user is named by its settings apart from the default user's (`[teacher]`, `sim/gamepad.py`): "
        "`teacher.course_limit` is how far off the line it lets the robot go before it steps in (a "
        "stricter user: lower), `teacher.reaction` how long it takes to react (a slower user: higher). "
        "Produced by `lira-hw experiment --sweep`; each user's runs are kept apart, keyed by their settings."
    )


def write_sensitivity(
    out: Path, world: str, by_user: Mapping[str, Sequence[Mapping[str, Any]]], strategies: Sequence[str]
) -> Path:
    """``OUT/sensitivity.md``: the users side by side, their orderings and the wall time of their runs."""
    users = {user: by_strategy(runs, strategies) for user, runs in by_user.items()}
    seeds = sorted({r["seed"] for runs in by_user.values() for r in runs})
    length = next((r["final_lap"]["course_length"] for runs in by_user.values() for r in runs), 0.0)
    minutes = {user: sum(r["wall_time_s"] for r in runs) / 60 for user, runs in by_user.items()}
    path = out / "sensitivity.md"
    path.write_text(
        "\n\n".join(
            [
                "# How much the findings depend on the user",
                _intro(world, strategies, seeds, length, len(users)),
                "## Findings",
                "\n".join(sensitivity_findings(users)),
                "## The users side by side",
                "Per run, mean (min-max) over the seeds; hand-offs and seconds at the gamepad over the "
                "teaching laps. Each user's full report: "
                + ", ".join(f"[{user}](users/{user_dir(user)}/{report_name(world)})" for user in users)
                + ".",
                markdown_table(SENS_HEADER, sensitivity_rows(users)),
                "## Wall time",
                "\n".join(f"- {user}: {m:.0f} min of runs." for user, m in minutes.items()),
            ]
        )
        + "\n"
    )
    return path
