"""Worlds as data: seeded, reproducible, drivable, and the centre line's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.errors import ConfigError
from sim.polyline import Polyline
from sim.world import QUICK_LENGTH, STEP, make_world, training_world, world_from_config


@pytest.mark.parametrize("name", ["line", "forest", "paper-course"])
def test_same_seed_same_world_other_seed_other_world(name):
    a, b, c = make_world(name, 4), make_world(name, 4), make_world(name, 5)
    assert a == b
    assert a != c
    if name != "forest":  # the forest's route is straight by design; its obstacles move
        assert a.centre != c.centre
    assert a.obstacles != c.obstacles or name == "line"


def test_paper_course_is_120_m_with_21_obstacles_standing_on_the_painted_line():
    world = make_world("paper-course", 0)
    assert world.length == pytest.approx(120.0, abs=0.01)
    assert world.painted
    assert len(world.obstacles) == 21
    for o in world.obstacles:
        proj = world.line.project(o.x, o.y)
        assert abs(proj.distance) < 1e-6
        assert o.height > 0.26  # the LiDAR plane cuts every obstacle
        assert 0.24 <= o.width <= 0.36
    progress = sorted(world.line.project(o.x, o.y).progress for o in world.obstacles)
    assert progress[0] > 4.0 and progress[-1] < world.length - 2.0
    assert min(np.diff(progress)) > 2.0


def test_short_course_keeps_the_obstacle_density():
    world = make_world("paper-course", 2, length=QUICK_LENGTH)
    assert world.length == pytest.approx(QUICK_LENGTH, abs=0.01)
    assert len(world.obstacles) == round(21 * QUICK_LENGTH / 120)
    assert len(make_world("paper-course", 2, length=30, obstacles=2).obstacles) == 2


@pytest.mark.parametrize("seed", range(4))
def test_curves_are_wide_and_the_course_never_comes_back_near_itself(seed):
    world = make_world("paper-course", seed)
    pts = world.line.points
    heading = np.unwrap(np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0])))
    curvature = np.abs(np.diff(heading)) / STEP
    assert curvature.max() <= 1 / 2.0 + 1e-6  # radius >= 2 m: easy at 0.2 m/s and 210 deg/s
    assert np.abs(heading).max() <= math.radians(60.0) + 0.05
    far_apart = pts[::10]
    d = np.hypot(*(far_apart[:, None, :] - far_apart[None, :, :]).transpose(2, 0, 1))
    along = np.abs(np.arange(len(far_apart))[:, None] - np.arange(len(far_apart))[None, :]) * 10 * STEP
    assert np.all(d[along >= 8.0] >= 3.0)


def test_forest_obstacles_are_spread_and_some_block_the_route():
    world = make_world("forest", 1)
    assert not world.painted
    xy = np.array([(o.x, o.y) for o in world.obstacles])
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1)) + np.eye(len(xy)) * 99
    assert d.min() >= 1.8
    assert np.sum(np.abs(xy[:, 1]) < 0.3) >= 5


def test_world_from_config_reads_sim_keys_and_refuses_unknown_worlds():
    config = config_mod.load(None, ["sim.world=line", "sim.seed=3", "sim.length=20", "sim.line_width=0.1"])
    world = world_from_config(config)
    assert (world.name, world.seed, world.line_width) == ("line", 3, 0.1)
    assert world.length == pytest.approx(20.0, abs=0.01)
    with pytest.raises(ConfigError, match=r"sim\.world"):
        make_world("moon")
    with pytest.raises(ConfigError, match=r"sim\.obstacles"):
        make_world("paper-course", 0, length=20, obstacles=40)


def test_polyline_distance_progress_and_tangent():
    line = Polyline(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 3.0]]))
    assert line.length == pytest.approx(5.0)
    p = line.project(1.0, 0.5)
    assert (p.progress, p.distance, p.x, p.y, p.heading) == pytest.approx((1.0, 0.5, 1.0, 0.0, 0.0))
    assert line.signed_distance(1.0, -0.25) == pytest.approx(-0.25)  # right of the line is negative
    p = line.project(2.5, 2.0)
    assert (p.progress, p.distance, p.heading) == pytest.approx((4.0, -0.5, math.pi / 2))
    assert line.points_at(3.0) == pytest.approx([2.0, 1.0])
    # a U-turn: near a previous progress only the nearby part of the line is searched
    xs = np.arange(0.0, 4.01, 0.5)
    u = Polyline(np.vstack([np.stack([xs, 0 * xs], 1), np.stack([xs[::-1], 0 * xs + 1], 1)]))
    assert u.project(1.0, 0.6).progress == pytest.approx(8.0)
    assert u.project(1.0, 0.6, near=1.0, window=1.0).progress == pytest.approx(1.0)
    assert u.project(1.0, 0.6, near=1.0, window=1.0).distance == pytest.approx(0.6)
    idx = line.simplified(1e-9)
    assert list(idx) == [0, 1, 2]


@pytest.mark.parametrize("seed", range(3))
def test_corridor_has_walls_both_sides_and_three_obstacles_on_its_white_line(seed):
    world = make_world("corridor", seed)
    assert world.length == pytest.approx(24.0, abs=0.01)
    assert world.painted and world.line_shade == 1.0 and world.floor_shade < 0.5  # white on dark
    assert world.obstacle_shade > 0.9  # white, as the line: the camera can hardly tell them apart
    assert len(world.obstacles) == 3
    for o in world.obstacles:
        assert abs(world.line.project(o.x, o.y).distance) < 1e-6  # standing on the line
        assert o.height > 0.26  # the LiDAR plane cuts every obstacle
    # the walls' inner faces run 1 m either side of the line, along its whole length
    sides = {1: 0, -1: 0}
    for w in world.walls:
        d = world.line.project(w.x, w.y).distance
        sides[int(math.copysign(1, d))] += w.length
        assert w.height > 0.26
    for along in sides.values():
        assert along >= 0.9 * world.length
    probe = world.line.points[:: int(1.0 / STEP)]
    normals = world.line.normals()[:: int(1.0 / STEP)]
    for p, n in zip(probe, normals, strict=True):
        for side in (1, -1):
            inside, beyond = p + side * 0.95 * n, p + side * 1.05 * n
            assert not _in_any_wall(world.walls, *inside)
            assert _in_any_wall(world.walls, *beyond)


def test_corridor_bends_and_never_folds_back():
    for seed in range(6):
        pts = make_world("corridor", seed).line.points
        heading = np.unwrap(np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0])))
        assert np.abs(heading).max() <= math.radians(90.0) + 0.02
        curvature = np.abs(np.diff(heading)) / STEP
        assert curvature.max() <= 1 / 1.5 + 1e-6
        bends = np.diff((curvature > 0.1).astype(int)) == 1
        assert bends.sum() == 2


def test_corridor_layouts_repeat_for_a_seed_differ_by_seed_and_the_empty_one_has_no_obstacles():
    a, b, c = make_world("corridor", 7), make_world("corridor", 7), make_world("corridor", 8)
    assert a == b
    assert a.centre != c.centre and a.obstacles != c.obstacles
    empty = make_world("corridor-empty", 7)
    assert empty.obstacles == () and empty.centre == a.centre and empty.walls == a.walls
    assert len(make_world("corridor", 0, length=30).obstacles) == 3  # three for any length
    with pytest.raises(ConfigError, match=r"sim\.length"):
        make_world("corridor", 0, length=12)


def _in_any_wall(walls, x: float, y: float) -> bool:
    """True when (x, y) lies inside one of the wall boxes."""
    for w in walls:
        c, s = math.cos(w.yaw), math.sin(w.yaw)
        fx, fy = c * (x - w.x) + s * (y - w.y), -s * (x - w.x) + c * (y - w.y)
        if abs(fx) <= w.length / 2 and abs(fy) <= w.width / 2:
            return True
    return False


def test_each_teaching_world_names_the_worlds_its_experts_train_in():
    assert training_world("camera", "corridor") == "corridor-empty"  # the line, no obstacles
    assert training_world("lidar", "corridor") == "forest"  # an open space with obstacles, no walls
    assert (training_world("lidar", "paper-course"), training_world("camera", "paper-course")) == (
        "forest",
        "line",
    )
    assert training_world("camera", "line") == "line"  # a world by name is itself
    assert not make_world("forest", 0).walls
