"""Simulated worlds declared as data: a centre line, whether it is painted, and obstacles, all from a seed.

- ``line``: a winding black line on a light floor (the camera expert's training course).
- ``forest``: obstacles scattered on open floor along an unpainted straight route (the LiDAR expert's).
- ``paper-course``: the paper's test, a 120 m black line with 21 black obstacles standing on it, so the
  floor camera cannot tell an obstacle from the line while the LiDAR (26 cm up) sees only obstacles.
- ``corridor``: the paper's real-world test (Sect. IV-B): a 24 m corridor, 2 m wide between grey walls,
  a white line along its middle on a dark floor, three white obstacles standing on the line (the
  camera can hardly tell them from it). Two bends of 45-90 degrees each (radius 1.5 m at the line,
  0.5 m at the inner wall), one between each pair of obstacles, the corridor's heading within 90
  degrees of +x so it never folds back; obstacles only on the straights, >= 1 m from a bend, so that
  passing one and taking a bend are separate tasks. 24 m holds three obstacles at the paper-course's
  density (one per 5.7 m) with a lead-in and a run-out; the walls are 1 m from the line, beyond the
  0.75 m at which a lap has left the course, so a novice that stays on the course never touches them,
  while the LiDAR sees them all the way (something its expert, trained in the forest, never saw).
- ``corridor-empty``: the same corridor (same seed: same bends and walls) without obstacles: where
  the camera expert learns to follow the white line.

Same name, seed and parameters give the same world; the generator keeps curves wide (radius >= 2 m) and
the heading within 60 degrees of the course's direction, so the course never comes back near itself.
"""

from __future__ import annotations

import itertools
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
    """An obstacle standing on the floor (or a piece of wall): a box (``length`` along ``yaw``) or a
    cylinder."""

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
    """A world kind's own length, obstacle count, whether its centre line is painted, its grey levels
    (0 black, 1 white: what the camera sees) and, for a corridor, the width between its walls [m]."""

    length: float
    obstacles: int
    painted: bool
    floor: float = 0.85
    paint: float = 0.0
    solid: float = 0.0
    corridor: float = 0.0
    fixed_count: bool = False  # the obstacle count stays as it is for any length (else: the density)


CORRIDOR = {"length": 24.0, "painted": True, "floor": 0.3, "paint": 1.0, "solid": 0.95, "corridor": 2.0}
WORLDS: dict[str, WorldDefaults] = {
    "line": WorldDefaults(length=60.0, obstacles=0, painted=True),
    "forest": WorldDefaults(length=40.0, obstacles=30, painted=False),
    "paper-course": WorldDefaults(length=120.0, obstacles=21, painted=True),
    "corridor": WorldDefaults(obstacles=3, fixed_count=True, **CORRIDOR),
    "corridor-empty": WorldDefaults(obstacles=0, fixed_count=True, **CORRIDOR),
}
WALL_SHADE = 0.6  # the corridor's walls: between the dark floor and the white line and obstacles
WALL_THICKNESS, WALL_HEIGHT = 0.1, 1.0  # [m]
CORRIDOR_SLOTS = 3  # the corridor's bends lie between the slots of its three obstacles
BEND_RADIUS = 1.5  # [m] at the centre line
CORRIDOR_MIN = 20.0  # [m]: room for three obstacle slots with a bend between each two

# The world each expert trains in, for each world a novice is taught in: on the paper-course the
# LiDAR's forest and the camera's black line (Sect. IV-A); in the corridor the same open forest for
# the LiDAR (the paper's "open space with obstacles") and the corridor without obstacles for the camera
# (Sect. IV-B). The forest's obstacles stand on open floor with no walls, so the corridor's walls are
# something the LiDAR expert never saw.
SENSOR_WORLDS = {
    "paper-course": {"lidar": "forest", "camera": "line"},
    "corridor": {"lidar": "forest", "camera": "corridor-empty"},
}
SENSORS = ("lidar", "camera")  # the experts, one per sensor


def training_world(sensor: str, world: str) -> str:
    """The world ``sensor``'s expert trains in: its own for a teaching world, else ``world`` itself."""
    return SENSOR_WORLDS[world][sensor] if world in SENSOR_WORLDS else world


@dataclass(frozen=True)
class WorldSpec:
    """Everything that makes a world: the centre line (points), its paint, and the obstacles."""

    name: str
    seed: int
    centre: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...] = ()
    painted: bool = True
    line_width: float = 0.08
    walls: tuple[Obstacle, ...] = ()
    corridor_width: float = 0.0  # [m] between the walls' inner faces (0: no walls)
    floor_shade: float = 0.85
    line_shade: float = 0.0
    obstacle_shade: float = 0.0

    @property
    def solids(self) -> tuple[Obstacle, ...]:
        """Everything the robot can hit and the LiDAR sees: the obstacles and the walls."""
        return self.obstacles + self.walls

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
        obstacles = kind.obstacles if kind.fixed_count else round(kind.obstacles * length / kind.length)
    rng = np.random.default_rng([seed, _NAME_SALT[name]])
    walls: list[Obstacle] = []
    if name == "forest":
        centre = np.stack([np.arange(0.0, length + 1e-9, STEP), np.zeros(int(length / STEP + 1e-9) + 1)], 1)
        placed = _forest(rng, Polyline(centre), obstacles, obstacle_size)
    elif kind.corridor:
        if length < CORRIDOR_MIN:
            raise ConfigError("sim.length", f"a corridor needs at least {CORRIDOR_MIN:.0f} m, got {length}")
        centre = corridor_line(rng, length)
        placed = _on_line(rng, Polyline(centre), obstacles, obstacle_size, jitter=0.1)
        walls = corridor_walls(Polyline(centre), kind.corridor)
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
        walls=tuple(walls),
        corridor_width=kind.corridor,
        floor_shade=kind.floor,
        line_shade=kind.paint,
        obstacle_shade=kind.solid,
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


_NAME_SALT = {"line": 1, "forest": 2, "paper-course": 3, "corridor": 4, "corridor-empty": 4}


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


def corridor_line(rng: np.random.Generator, length: float) -> np.ndarray:
    """Points every ``STEP`` m of the corridor's centre line, shape (N, 2): straights joined by two
    bends of 45-90 degrees (radius ``BEND_RADIUS``), each centred between two obstacle slots.

    The slots are those of ``_on_line`` for ``CORRIDOR_SLOTS`` obstacles, so the corridor and the
    corridor without obstacles of one seed have the same bends. The second bend turns back when the
    same way would take the heading beyond 90 degrees of +x.
    """
    n = round(length / STEP)
    first, last = _ON_LINE_SPAN[0], length - _ON_LINE_SPAN[1]
    spacing = (last - first) / CORRIDOR_SLOTS
    curvature, heading = np.zeros(n), 0.0
    for k in range(1, CORRIDOR_SLOTS):
        turn = math.copysign(rng.uniform(math.radians(45.0), math.radians(90.0)), rng.uniform(-1.0, 1.0))
        if abs(heading + turn) > math.radians(90.0) + 1e-9:
            turn = -turn
        steps = round(BEND_RADIUS * abs(turn) / STEP)
        mid = round((first + k * spacing) / STEP)
        curvature[max(0, mid - steps // 2) : mid - steps // 2 + steps] = math.copysign(
            1.0 / BEND_RADIUS, turn
        )
        heading += turn
    headings = np.concatenate([[0.0], np.cumsum(curvature * STEP)])
    mid_h = (headings[:-1] + headings[1:]) / 2
    steps_xy = np.stack([np.cos(mid_h), np.sin(mid_h)], 1) * STEP
    return np.vstack([[0.0, 0.0], np.cumsum(steps_xy, axis=0)])


def corridor_walls(line: Polyline, width: float, tolerance: float = 0.01) -> list[Obstacle]:
    """The corridor's two walls as thin boxes whose inner faces run ``width / 2`` either side of the
    line: one box per straight, short ones round a bend (within ``tolerance`` of the true curve)."""
    walls = []
    for side in (1.0, -1.0):
        offset = width / 2 + WALL_THICKNESS / 2
        edge = Polyline(line.points + side * offset * line.normals())
        pts = edge.points[edge.simplified(tolerance)]
        for (x0, y0), (x1, y1) in itertools.pairwise(pts):
            length = math.hypot(x1 - x0, y1 - y0) + WALL_THICKNESS  # overlapping: no gap at a joint
            yaw = math.atan2(y1 - y0, x1 - x0)
            walls.append(
                Obstacle((x0 + x1) / 2, (y0 + y1) / 2, "box", length, WALL_THICKNESS, WALL_HEIGHT, yaw)
            )
    return walls


def _jittered(rng: np.random.Generator, size: float) -> float:
    return float(size * rng.uniform(0.8, 1.2))


_ON_LINE_SPAN = (4.5, 2.5)  # [m] kept free of obstacles at the start and at the end of a course


def _on_line(
    rng: np.random.Generator, line: Polyline, count: int, size: float, *, jitter: float = 0.2
) -> list[Obstacle]:
    """``count`` boxes centred on the line, evenly spread with jitter (a fraction of their spacing),
    clear of the start and the end."""
    if count <= 0:
        return []
    first, last = _ON_LINE_SPAN[0], line.length - _ON_LINE_SPAN[1]
    spacing = (last - first) / count
    if spacing < 2.0:
        raise ConfigError("sim.obstacles", f"{count} obstacles do not fit on a {line.length:.0f} m course")
    out = []
    for k in range(count):
        s = first + (k + 0.5) * spacing + rng.uniform(-jitter, jitter) * spacing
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
