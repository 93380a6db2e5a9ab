"""The scripted teacher: it drives courses cleanly, and takes the gamepad when a person would."""

from __future__ import annotations

import math

import pytest
from sim.teacher import Teacher, TeacherGamepad, TeacherParams, drive

from lira_hw import config as config_mod
from lira_hw.interfaces import Twist
from sim.physics import SimWorld
from sim.world import QUICK_LENGTH, make_world

NAMES = ("novice", "lidar", "camera")
STOP = Twist()


@pytest.mark.parametrize(("name", "seed", "length"), [("paper-course", 7, QUICK_LENGTH), ("forest", 2, 15.0)])
def test_teacher_alone_drives_a_short_course_without_a_collision(name, seed, length):
    spec = make_world(name, seed, length=length)
    assert spec.obstacles
    with SimWorld(spec) as world:
        result = drive(world, Teacher(spec))
    assert result.done and result.collisions == 0
    assert result.min_clearance > 0.1
    assert result.sim_time < 1.5 * spec.length / 0.2
    # it swerves around obstacles and comes back: off the line only near them
    assert 0.05 < result.rms_distance < 0.35
    assert result.max_distance < 0.8


def test_teacher_follows_a_plain_line_closely():
    spec = make_world("line", 1, length=12.0)
    with SimWorld(spec) as world:
        result = drive(world, Teacher(spec))
    assert result.done and result.rms_distance < 0.02


@pytest.fixture
def pad():
    config = config_mod.load(None, ["sim.world=paper-course", f"sim.length={QUICK_LENGTH}"])
    world = SimWorld.from_config(config)
    with TeacherGamepad.from_config(config, world=world) as pad:
        yield pad
    world.close()


def advance(pad: TeacherGamepad, ticks: int, **decision) -> None:
    """Let the teacher's own action drive for ``ticks``, telling the pad each tick's decision."""
    world = pad.world
    for _ in range(ticks):
        truth = world.ground_truth()
        action = pad.teacher.desired_action(truth)
        pad.observe_command(action)
        if decision:
            pad.observe_decision(truth.stamp, **decision)
        pad.read()
        world.command = action
        world.step()


def decision(queried: bool, lidar: Twist, camera: Twist, novice: Twist = STOP) -> dict:
    actions = (novice, lidar, camera)
    return {
        "queried": queried,
        "names": NAMES,
        "linear": [a.linear for a in actions],
        "angular": [a.angular for a in actions],
    }


def test_pad_leaves_the_robot_alone_while_all_goes_well(pad):
    advance(pad, 10)
    state = pad.read()
    assert not state.deadman and not state.long_term and not state.active
    assert pad.takeovers == 0


def test_pad_takes_over_when_asked_and_lets_go_after_the_hold(pad):
    world = pad.world
    truth = world.ground_truth()
    pad.observe_decision(truth.stamp, **decision(True, Twist(0.0, 1.0), Twist(0.0, -1.0)))
    state = pad.read()
    desired = pad.teacher.desired_action(truth)
    assert state.deadman and state.active and pad.reason == "asked"
    assert (state.linear, state.angular) == pytest.approx(
        (desired.linear / 0.2, desired.angular / math.radians(210.0))
    )
    advance(pad, 7, **decision(False, Twist(0.0, 1.0), Twist(0.0, -1.0)))
    assert not pad.read().deadman  # 1 s hold is over and the robot is on its path
    assert pad.takeovers == 1


def test_pad_takes_over_when_the_robot_is_off_the_path(pad):
    pad.world.set_pose(1.5, 0.4, 0.0)
    state = pad.read()
    assert state.deadman and "off the path" in pad.reason
    pad.world.set_pose(1.5, 0.0, math.radians(60))
    advance(pad, 6)
    pad.world.set_pose(2.0, 0.0, math.radians(60))
    assert pad.read().deadman and "heading" in pad.reason


def test_pad_takes_over_from_a_wrong_command_only_after_its_patience(pad):
    world = pad.world
    held = []
    for _ in range(5):
        pad.observe_command(Twist(0.2, -3.0))  # hard right on a straight
        held.append(pad.read().deadman)
        world.command = pad.teacher.desired_action(world.ground_truth())
        world.step()
    # patience 0.6 s: wrong at 0.0, 0.2, 0.4 s, taken over at 0.6 s
    assert held == [False, False, False, True, True]
    assert pad.reason == "wrong command"


def test_pad_holds_green_while_exactly_one_expert_agrees_with_it(pad):
    world = pad.world
    truth = world.ground_truth()
    mine = pad.teacher.desired_action(truth)
    wrong = Twist(0.05, -2.0)
    pad.observe_decision(truth.stamp, **decision(False, lidar=wrong, camera=mine))
    assert pad.read().long_term
    pad.observe_decision(truth.stamp, **decision(False, lidar=mine, camera=mine))
    assert pad.read().long_term  # keeps the expert it chose while that one still agrees
    pad.observe_decision(truth.stamp, **decision(False, lidar=mine, camera=wrong))
    assert pad.read().long_term  # switched to the one that agrees
    pad.observe_decision(truth.stamp, **decision(False, lidar=wrong, camera=wrong))
    assert not pad.read().long_term
    pad.observe_decision(truth.stamp, **decision(False, lidar=mine, camera=mine, novice=mine))
    assert not pad.read().long_term  # two agree: no single expert to keep; the novice never counts


def test_teacher_params_come_from_config():
    config = config_mod.load(
        None, ["teacher.clearance=0.3", "teacher.heading_tol_deg=30", "base.max_linear=0.15"]
    )
    params = TeacherParams.from_config(config)
    assert params.clearance == 0.3
    assert params.heading_tol == pytest.approx(math.radians(30))
    assert params.speed == 0.15 and params.max_linear == 0.15
    spec = make_world("paper-course", 0, length=QUICK_LENGTH)
    wide = Teacher(spec, params)
    narrow = Teacher(spec, TeacherParams(clearance=0.1))
    o = spec.obstacles[0]
    s = spec.line.project(o.x, o.y).progress
    assert abs(wide.offset_at(s)) > abs(narrow.offset_at(s)) + 0.15


def test_teacher_keeps_to_the_other_side_when_the_robot_already_took_it(pad):
    world, teacher = pad.world, pad.teacher
    o = world.spec.obstacles[0]
    s_o = world.spec.line.project(o.x, o.y).progress
    s = s_o - 0.5
    planned = teacher.offset_at(s)
    assert abs(planned) > 0.4
    (x, y), heading = world.spec.line.points_at(s), float(world.spec.line.heading_at(s))
    world.set_pose(x + planned * math.sin(heading), y - planned * math.cos(heading), heading)  # mirrored
    assert abs(teacher.tracking_error(world.ground_truth())[0]) < 0.05
    assert not pad.read().deadman  # passing safely on the other side is fine
    result = drive(world, teacher)
    assert result.done and result.collisions == 0 and result.min_clearance > 0.1


def test_driven_into_an_obstacle_the_teacher_backs_off_and_goes_round(pad):
    world, teacher = pad.world, pad.teacher
    o = world.spec.obstacles[1]
    s_o = world.spec.line.project(o.x, o.y).progress
    (x, y), heading = world.spec.line.points_at(s_o - 1.5), float(world.spec.line.heading_at(s_o - 1.5))
    world.set_pose(x, y, heading)
    world.command = Twist(0.2, 0.0)
    for _ in range(40):  # straight on, into the obstacle
        world.step()
    assert world.ground_truth().collision and world.ground_truth().collisions == 1
    assert pad.read().deadman  # a person would grab the pad now
    while world.ground_truth().progress < s_o + 1.0 and world.clock() < 30.0:
        world.command = teacher.desired_action(world.ground_truth())
        world.step()
    assert world.ground_truth().progress >= s_o + 1.0
    assert world.ground_truth().collisions == 1


@pytest.mark.parametrize(("name", "length"), [("paper-course", QUICK_LENGTH), ("forest", 15.0)])
def test_the_teacher_never_takes_the_pad_from_its_own_driving(name, length):
    config = config_mod.load(None, [f"sim.world={name}", f"sim.length={length}", "sim.seed=1"])
    with SimWorld.from_config(config) as world, TeacherGamepad.from_config(config, world=world) as pad:
        while not world.ground_truth().done and world.clock() < 300:
            action = pad.teacher.desired_action(world.ground_truth())
            pad.observe_command(action)
            assert not pad.read().deadman, pad.reason
            world.command = action
            world.step()
        assert world.ground_truth().done and pad.takeovers == 0
