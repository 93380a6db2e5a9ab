"""The path planner and the in-process driving loop: the teacher alone drives courses cleanly."""

from __future__ import annotations

import math

import pytest

from lira_hw import config as config_mod
from lira_hw.interfaces import Twist
from sim.drive import drive
from sim.physics import SimWorld
from sim.planner import Planner, PlannerParams
from sim.world import QUICK_LENGTH, make_world


@pytest.mark.parametrize(("name", "seed", "length"), [("paper-course", 7, QUICK_LENGTH), ("forest", 2, 15.0)])
def test_teacher_alone_drives_a_short_course_without_a_collision(name, seed, length):
    spec = make_world(name, seed, length=length)
    assert spec.obstacles
    with SimWorld(spec) as world:
        result = drive(world, Planner(spec))
    assert result.done and result.collisions == 0
    assert result.min_clearance > 0.1
    assert result.sim_time < 1.5 * spec.length / 0.2
    # it swerves around obstacles and comes back: off the line only near them
    assert 0.05 < result.rms_distance < 0.35
    assert result.max_distance < 0.8


def test_teacher_follows_a_plain_line_closely():
    spec = make_world("line", 1, length=12.0)
    with SimWorld(spec) as world:
        result = drive(world, Planner(spec))
    assert result.done and result.rms_distance < 0.02


def test_planner_params_come_from_config():
    config = config_mod.load(None, ["teacher.clearance=0.3", "base.max_linear=0.15"])
    params = PlannerParams.from_config(config)
    assert params.clearance == 0.3
    assert params.speed == 0.15 and params.max_linear == 0.15
    spec = make_world("paper-course", 0, length=QUICK_LENGTH)
    wide = Planner(spec, params)
    narrow = Planner(spec, PlannerParams(clearance=0.1))
    o = spec.obstacles[0]
    s = spec.line.project(o.x, o.y).progress
    assert abs(wide.offset_at(s)) > abs(narrow.offset_at(s)) + 0.15


@pytest.fixture
def world():
    spec = make_world("paper-course", 0, length=QUICK_LENGTH)
    with SimWorld(spec) as world:
        yield world


def test_planner_keeps_to_the_other_side_when_the_robot_already_took_it(world):
    planner = Planner(world.spec)
    o = world.spec.obstacles[0]
    s_o = world.spec.line.project(o.x, o.y).progress
    s = s_o - 0.5
    planned = planner.offset_at(s)
    assert abs(planned) > 0.4
    (x, y), heading = world.spec.line.points_at(s), float(world.spec.line.heading_at(s))
    world.set_pose(x + planned * math.sin(heading), y - planned * math.cos(heading), heading)  # mirrored
    assert abs(planner.tracking_error(world.ground_truth())[0]) < 0.05
    result = drive(world, planner)
    assert result.done and result.collisions == 0 and result.min_clearance > 0.1


def test_driven_into_an_obstacle_the_planner_backs_off_and_goes_round(world):
    planner = Planner(world.spec)
    o = world.spec.obstacles[1]
    s_o = world.spec.line.project(o.x, o.y).progress
    (x, y), heading = world.spec.line.points_at(s_o - 1.5), float(world.spec.line.heading_at(s_o - 1.5))
    world.set_pose(x, y, heading)
    world.command = Twist(0.2, 0.0)
    for _ in range(40):  # straight on, into the obstacle
        world.step()
    assert world.ground_truth().collision and world.ground_truth().collisions == 1
    while world.ground_truth().progress < s_o + 1.0 and world.clock() < 30.0:
        world.command = planner.desired_action(world.ground_truth())
        world.step()
    assert world.ground_truth().progress >= s_o + 1.0
    assert world.ground_truth().collisions == 1
