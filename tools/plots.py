"""Plots people would rather look at than tables: trajectories coloured by who drove, label counts."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

SOURCE_COLOURS = {
    "human": "#d62728",
    "expert:lidar": "#1f77b4",
    "expert:camera": "#2ca02c",
    "average": "#ff7f0e",
    "novice": "#7f7f7f",
    "none": "#000000",
}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _course(ax: Any, spec: Any) -> None:
    """The centre line and the obstacles of a world spec."""
    centre = np.array(spec.centre)
    ax.plot(centre[:, 0], centre[:, 1], color="#cccccc", lw=4, zorder=1, label="centre line")
    for o in spec.obstacles:
        ax.add_patch(_pyplot().Circle((o.x, o.y), o.radius, color="black", zorder=2, label="_obstacle"))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def plot_laps(spec: Any, laps: Sequence[Any], path: Path, title: str = "") -> Path:
    """One panel per lap: the trajectory over the course, each tick coloured by who was in control."""
    plt = _pyplot()
    centre = np.array(spec.centre)
    width, height = np.ptp(centre[:, 0]) + 2.0, np.ptp(centre[:, 1]) + 2.0
    panel = (12.0, float(np.clip(12.0 * height / width, 2.5, 10.0)) + 1.0)
    fig, axes = plt.subplots(len(laps), 1, figsize=(panel[0], panel[1] * len(laps)), squeeze=False)
    for ax, lap in zip(axes[:, 0], laps, strict=True):
        _course(ax, spec)
        xy = np.array([(t.x, t.y) for t in lap.ticks]) if lap.ticks else np.zeros((0, 2))
        sources = [t.source for t in lap.ticks]
        for source, colour in SOURCE_COLOURS.items():
            mask = np.array([s == source for s in sources], dtype=bool)
            if mask.any():
                ax.scatter(xy[mask, 0], xy[mask, 1], s=4, color=colour, zorder=3, label=source)
        kind = "teaching" if lap.teaching else "novice alone"
        ax.set_title(
            f"{kind}: {'finished' if lap.finished else 'not finished'}, {lap.collisions} collisions, "
            f"RMS {lap.rms_distance:.3f} m"
        )
        ax.legend(loc="best", fontsize=8, markerscale=3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_label_boxes(labels: Mapping[str, Sequence[float]], path: Path, ylabel: str = "human labels") -> Path:
    """A box plot of a count per strategy (the paper's Fig. 6)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    names = list(labels)
    ax.boxplot([labels[n] for n in names], showmeans=True)
    ax.set_xticks(range(1, len(names) + 1), names)
    for i, name in enumerate(names, start=1):
        ax.scatter(np.full(len(labels[name]), i), labels[name], s=12, color="#1f77b4", zorder=3)
    ax.set_ylabel(ylabel)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
