"""The person's effort while teaching: hand-offs, time at the gamepad, its share of the driving,
queries and human labels, per strategy, and how labels and hand-offs grow with the distance taught.

Labels are one measure of the effort; how often control changes hands is another (LazyDAgger's
context switches, ThriftyDAgger's and Fleet-DAgger's human time): a person who takes the gamepad
forty times for a few ticks each is worse off than one who takes it four times for the same labels.
The per-lap figures are ``tools.teaching.laps.Lap``'s; a run's totals are ``tools.teaching.session``'s
summary.
"""

from __future__ import annotations

import statistics
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

CURVE_STEP = 0.5  # [m] of distance taught between two points of a run's effort curve

EFFORT_HEADER = (
    "Strategy",
    "hand-offs",
    "seconds at the gamepad",
    "share of the driving",
    "queries",
    "human labels",
    "human labels per hand-off",
)


def spread(values: Iterable[float], fmt: str = "{:.0f}") -> str:
    """Mean and (min-max) of ``values``, or n/a."""
    v = [x for x in values if x is not None]
    if not v:
        return "n/a"
    return f"{fmt.format(statistics.fmean(v))} ({fmt.format(min(v))}-{fmt.format(max(v))})"


def effort_table(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> list[list[str]]:
    """Rows: the person's effort per run of each (named) strategy, mean (min-max) over its seeds."""
    rows = []
    for name, runs in groups.items():
        rows.append(
            [
                name,
                spread(r.get("handoffs") for r in runs),
                spread(r.get("human_seconds") for r in runs),
                spread((r.get("human_control_share") for r in runs), "{:.0%}"),
                spread(r["queries"] for r in runs),
                spread(r["labels_human"] for r in runs),
                spread(
                    (r["labels_human"] / r["handoffs"] for r in runs if r.get("handoffs")),
                    "{:.1f}",
                ),
            ]
        )
    return rows


def effort_curve(laps: Sequence[Any]) -> dict[str, list[float]]:
    """Cumulative human labels and hand-offs against the distance taught (metres of course gained,
    summed over the teaching laps), a point every ``CURVE_STEP`` m and at the end."""
    curve: dict[str, list[float]] = {"distance_m": [0.0], "human_labels": [0], "handoffs": [0]}
    taught, labels, handoffs = 0.0, 0, 0
    for lap in laps:
        previous, human = 0.0, False
        for t in lap.ticks:
            taught += max(0.0, t.progress - previous)
            previous = max(previous, t.progress)
            labels += t.label_source == "human"
            handoffs += t.source == "human" and not human  # control passed to the person
            human = t.source == "human"
            if taught >= curve["distance_m"][-1] + CURVE_STEP:
                _append(curve, taught, labels, handoffs)
    if (curve["distance_m"][-1], curve["human_labels"][-1], curve["handoffs"][-1]) != (
        round(taught, 2),
        labels,
        handoffs,
    ):
        _append(curve, taught, labels, handoffs)
    return curve


def _append(curve: dict[str, list[float]], taught: float, labels: int, handoffs: int) -> None:
    curve["distance_m"].append(round(taught, 2))
    curve["human_labels"].append(labels)
    curve["handoffs"].append(handoffs)


def plot_effort(groups: Mapping[str, Sequence[Mapping[str, Any]]], path: Path) -> Path:
    """Two panels: cumulative human labels and hand-offs against the distance taught, a line per run,
    a colour per strategy (runs kept without a curve are left out)."""
    from tools.plots import _pyplot, _save

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for colour, (name, runs) in zip(colours, groups.items(), strict=False):
        for i, r in enumerate(run for run in runs if run.get("effort_curve")):
            c = r["effort_curve"]
            for ax, key in zip(axes, ("human_labels", "handoffs"), strict=True):
                ax.plot(
                    c["distance_m"], c[key], color=colour, lw=1, alpha=0.8, label=name if i == 0 else None
                )
    for ax, what in zip(axes, ("human labels", "hand-offs to the person"), strict=True):
        ax.set_xlabel("distance taught [m]")
        ax.set_ylabel(f"cumulative {what}")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path, "the person's effort while teaching (a line per run)")
