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


def _obstacle_patch(o: Any, shade: float = 0.0) -> Any:
    """An obstacle's footprint to scale, in its grey (outlined in black): a rotated rectangle, or a
    circle for a cylinder."""
    plt = _pyplot()
    style = {"facecolor": str(shade), "edgecolor": "black", "lw": 0.8, "zorder": 2}
    if o.shape == "cylinder":
        return plt.Circle((o.x, o.y), o.width / 2, **style)
    c, s = np.cos(o.yaw), np.sin(o.yaw)
    corner = (o.x - c * o.length / 2 + s * o.width / 2, o.y - s * o.length / 2 - c * o.width / 2)
    return plt.Rectangle(corner, o.length, o.width, angle=float(np.degrees(o.yaw)), **style)


def _course(ax: Any, spec: Any) -> None:
    """The centre line, the obstacles and the walls of a world spec, to scale."""
    from sim.world import WALL_SHADE

    centre = np.array(spec.centre)
    ax.plot(centre[:, 0], centre[:, 1], color="#cccccc", lw=1.5, zorder=1, label="centre line")
    for o in spec.obstacles:
        ax.add_patch(_obstacle_patch(o, spec.obstacle_shade))
    for o in spec.walls:
        ax.add_patch(_obstacle_patch(o, WALL_SHADE))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def _by_source(ax: Any, x: np.ndarray, y: np.ndarray, sources: Sequence[str], size: float = 4) -> None:
    """Points coloured by who drove, with a legend entry per source present."""
    for source, colour in SOURCE_COLOURS.items():
        mask = np.array([s == source for s in sources], dtype=bool)
        if mask.any():
            ax.scatter(x[mask], y[mask], s=size, color=colour, zorder=3, label=source, linewidths=0)


def _save(fig: Any, path: Path, title: str = "") -> Path:
    """Title, lay out, write the PNG (its folder made if need be) and close the figure."""
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def _lap_title(name: str, lap: Any) -> str:
    """What a lap panel says: whose lap, whether it finished, collisions, RMS distance to the line."""
    finished = "finished" if lap.finished else "not finished"
    return f"{name}: {finished}, {lap.collisions} collisions, RMS {lap.rms_distance:.3f} m"


def plot_laps(spec: Any, laps: Sequence[Any], path: Path, title: str = "", names: Sequence[str] = ()) -> Path:
    """One panel per lap: the trajectory over the course (obstacles to scale), each tick coloured by
    who was in control; ``names`` head the panels."""
    plt = _pyplot()
    centre = np.array(spec.centre)
    width, height = np.ptp(centre[:, 0]) + 2.0, np.ptp(centre[:, 1]) + 2.0
    panel = (12.0, float(np.clip(12.0 * height / width, 2.5, 10.0)) + 1.0)
    fig, axes = plt.subplots(len(laps), 1, figsize=(panel[0], panel[1] * len(laps)), squeeze=False)
    for i, (ax, lap) in enumerate(zip(axes[:, 0], laps, strict=True)):
        _course(ax, spec)
        xy = np.array([(t.x, t.y) for t in lap.ticks]) if lap.ticks else np.zeros((0, 2))
        _by_source(ax, xy[:, 0], xy[:, 1], [t.source for t in lap.ticks])
        kind = (f"{names[i]}: " if i < len(names) else "") + ("teaching" if lap.teaching else "novice alone")
        ax.set_title(_lap_title(kind, lap))
        ax.legend(loc="best", fontsize=8, markerscale=3)
    return _save(fig, path, title)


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
    return _save(fig, path)


def plot_offsets(
    spec: Any, laps: Mapping[str, Any], path: Path, *, limit: float | None = None, title: str = ""
) -> Path:
    """One panel per named lap: the signed distance to the centre line against the distance along the
    course, each tick coloured by who drove, a black tick along the bottom wherever the novice was
    unsure (its s at or above theta), every obstacle a band where it stands (to scale), and a
    corridor's walls as grey bands at their offset."""
    from sim.planner import line_footprint

    plt = _pyplot()
    fig, axes = plt.subplots(len(laps), 1, figsize=(14, 2.6 * len(laps)), squeeze=False, sharex=True)
    for ax, (name, lap) in zip(axes[:, 0], laps.items(), strict=True):
        for o in spec.obstacles:
            s_o, d_o, half_s, half_d = line_footprint(spec, o)
            ax.add_patch(
                plt.Rectangle(
                    (s_o - half_s, d_o - half_d),
                    2 * half_s,
                    2 * half_d,
                    facecolor=str(spec.obstacle_shade),
                    edgecolor="black",
                    alpha=0.8,
                )
            )
        if spec.corridor_width:  # the walls, at their offset
            for sign in (-1, 1):
                ax.axhspan(sign * spec.corridor_width / 2, sign * 1.2, color="0.6", zorder=1)
        ax.axhline(0.0, color="#cccccc", lw=1, zorder=1)
        if limit is not None:
            for sign in (-1, 1):
                ax.axhline(sign * limit, color="#d62728", lw=0.8, ls=":", zorder=1)
        s = np.array([t.progress for t in lap.ticks])
        d = np.array([t.distance for t in lap.ticks])
        _by_source(ax, s, d, [t.source for t in lap.ticks], size=3)
        low = -1.2 if spec.walls else -1.0
        unsure = np.array([bool(t.novice_unsure) for t in lap.ticks], dtype=bool)
        if unsure.any():
            ax.scatter(
                s[unsure],
                np.full(unsure.sum(), low + 0.08),
                marker="|",
                s=30,
                color="black",
                linewidths=0.8,
                zorder=3,
                label="novice unsure",
            )
        ax.set_ylabel("offset [m]")
        ax.set_ylim(low, -low)
        ax.set_title(_lap_title(name, lap), fontsize=10)
        ax.legend(loc="upper right", fontsize=7, markerscale=3, ncol=6)
    axes[-1, 0].set_xlabel("distance along the course [m]")
    axes[-1, 0].set_xlim(0.0, spec.length)
    return _save(fig, path, title)
