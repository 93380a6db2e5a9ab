"""Simulated worlds declared as data: a centre line, whether it is painted, and obstacles, all from a seed.

- ``line``: a winding black line on a light floor (the camera expert's training course).
- ``forest``: obstacles scattered on open floor along an unpainted straight route (the LiDAR expert's).
- ``paper-course``: the paper's test, a 120 m black line with 21 black obstacles standing on it, so the
  floor camera cannot tell an obstacle from the line while the LiDAR (26 cm up) sees only obstacles.

Same name, seed and parameters give the same world; the generator keeps curves wide (radius >= 2 m) and
the heading within 60 degrees of the course's direction, so the course never comes back near itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from lira_hw.config import Config
from lira_hw.errors import ConfigError
from sim.polyline import Polyline

QUICK_LENGTH = 25.0  # [m] the short course of --quick runs; obstacles scale with the length
STEP = 0.1  # [m] spacing of the centre line's points


@dataclass(frozen=True)
class Obstacle:
    """A black obstacle standing on the floor: a box (``length`` along ``yaw``) or a cylinder."""

    x: float
    y: float
    shape: str = "box"
    length: float = 0.3
    width: float = 0.3
    height: float = 0.5
    yaw: float = 0.0

    @property
    def radius(self) -> float:
        """Radius of the smallest circle around the footprint [m]."""
        return self.width / 2 if self.shape == "cylinder" else math.hypot(self.length, self.width) / 2


@dataclass(frozen=True)
class WorldDefaults:
    """A world kind's own length, obstacle count and whether its centre line is painted."""

    length: float
    obstacles: int
    painted: bool


WORLDS: dict[str, WorldDefaults] = {
    "line": WorldDefaults(length=60.0, obstacles=0, painted=True),
    "forest": WorldDefaults(length=40.0, obstacles=30, painted=False),
    "paper-course": WorldDefaults(length=120.0, obstacles=21, painted=True),
}


@dataclass(frozen=True)
class WorldSpec:
    """Everything that makes a world: the centre line (points), its paint, and the obstacles."""

    name: str
    seed: int
    centre: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...] = ()
    painted: bool = True
    line_width: float = 0.08

    @cached_property
    def line(self) -> Polyline:
        """The centre line as a ``Polyline`` (distance, progress, closest point, tangent)."""
        return Polyline(np.array(self.centre))

    @property
    def length(self) -> float:
        """Length of the course along its centre line [m]."""
        return self.line.length

    @property
    def start(self) -> tuple[float, float, float]:
        """Where the robot starts: the line's first point, heading along it (x, y, yaw)."""
        x, y = self.centre[0]
        return x, y, float(self.line.heading_at(0.0))


def make_world(
    name: str,
    seed: int = 0,
    *,
    length: float | None = None,
    obstacles: int | None = None,
    obstacle_size: float = 0.3,
    line_width: float = 0.08,
) -> WorldSpec:
    """The world ``name`` for ``seed``; ``obstacles=None`` keeps the world's density for the length."""
    if name not in WORLDS:
        raise ConfigError("sim.world", f"unknown world {name!r}; known: {', '.join(WORLDS)}")
    kind = WORLDS[name]
    length = kind.length if length is None else float(length)
    if length < 6.0:
        raise ConfigError("sim.length", f"a course needs at least 6 m, got {length}")
    if obstacles is None:
        obstacles = round(kind.obstacles * length / kind.length)
    rng = np.random.default_rng([seed, _NAME_SALT[name]])
    if name == "forest":
        centre = np.stack([np.arange(0.0, length + 1e-9, STEP), np.zeros(int(length / STEP + 1e-9) + 1)], 1)
        placed = _forest(rng, Polyline(centre), obstacles, obstacle_size)
    else:
        centre = winding_line(rng, length)
        placed = _on_line(rng, Polyline(centre), obstacles, obstacle_size)
    return WorldSpec(
        name=name,
        seed=int(seed),
        centre=tuple((float(x), float(y)) for x, y in centre),
        obstacles=tuple(placed),
        painted=kind.painted,
        line_width=float(line_width),
    )


def world_from_config(config: Config) -> WorldSpec:
    """The world that ``[sim]`` asks for (world, seed, length, obstacles, sizes)."""
    sim = config["sim"]
    return make_world(
        sim["world"],
        sim["seed"],
        length=sim["length"] or None,
        obstacles=None if sim["obstacles"] < 0 else sim["obstacles"],
        obstacle_size=sim["obstacle_size"],
        line_width=sim["line_width"],
    )


_NAME_SALT = {"line": 1, "forest": 2, "paper-course": 3}


def winding_line(
    rng: np.random.Generator,
    length: float,
    *,
    min_radius: float = 2.0,
    max_heading: float = math.radians(60.0),
    lead_in: float = 3.0,
    lead_out: float = 2.0,
) -> np.ndarray:
    """Points every ``STEP`` m of a line of straights and arcs (radius >= ``min_radius``), shape (N, 2).

    It starts at the origin heading along +x, begins and ends with a straight, and its heading stays
    within ``max_heading`` of +x, so parts that are d m apart along it are at least d/2 m apart.
    """
    n = round(length / STEP)
    curvature = np.zeros(n)
    i, heading = int(lead_in / STEP), 0.0
    end = n - int(lead_out / STEP)
    while i < end:
        if rng.random() < 0.35:
            i += int(rng.uniform(1.0, 4.0) / STEP)
            continue
        target = rng.uniform(-max_heading, max_heading)
        while abs(target - heading) < math.radians(20.0):
            target = rng.uniform(-max_heading, max_heading)
        radius = rng.uniform(min_radius, 2.5 * min_radius)
        steps = min(round(radius * abs(target - heading) / STEP), end - i)
        curvature[i : i + steps] = math.copysign(1.0 / radius, target - heading)
        heading += steps * STEP * curvature[i]
        i += steps
    headings = np.concatenate([[0.0], np.cumsum(curvature * STEP)])
    mid = (headings[:-1] + headings[1:]) / 2
    steps_xy = np.stack([np.cos(mid), np.sin(mid)], 1) * STEP
    return np.vstack([[0.0, 0.0], np.cumsum(steps_xy, axis=0)])


def _jittered(rng: np.random.Generator, size: float) -> float:
    return float(size * rng.uniform(0.8, 1.2))


def _on_line(rng: np.random.Generator, line: Polyline, count: int, size: float) -> list[Obstacle]:
    """``count`` boxes centred on the line, evenly spread with jitter, clear of the start and the end."""
    if count <= 0:
        return []
    first, last = 4.5, line.length - 2.5
    spacing = (last - first) / count
    if spacing < 2.0:
        raise ConfigError("sim.obstacles", f"{count} obstacles do not fit on a {line.length:.0f} m course")
    out = []
    for k in range(count):
        s = first + (k + 0.5) * spacing + rng.uniform(-0.2, 0.2) * spacing
        (x, y), yaw = line.points_at(s), float(line.heading_at(s))
        out.append(Obstacle(float(x), float(y), "box", _jittered(rng, size), _jittered(rng, size), 0.5, yaw))
    return out


def _forest(rng: np.random.Generator, line: Polyline, count: int, size: float) -> list[Obstacle]:
    """``count`` cylinders in a 5 m wide strip along the route, half of them on it, >= 1.8 m apart."""
    out: list[Obstacle] = []
    for _ in range(count * 200):
        if len(out) == count:
            break
        x = rng.uniform(3.5, line.length - 1.5)
        y = rng.uniform(-0.25, 0.25) if rng.random() < 0.5 else rng.choice([-1, 1]) * rng.uniform(0.25, 2.5)
        if all(math.hypot(x - o.x, y - o.y) >= 1.8 for o in out):
            d = _jittered(rng, size)
            out.append(Obstacle(float(x), float(y), "cylinder", d, d, 0.5))
    if len(out) < count:
        raise ConfigError("sim.obstacles", f"{count} obstacles do not fit in a {line.length:.0f} m forest")
    return sorted(out, key=lambda o: o.x)
