"""The scripted user at the gamepad: it answers queries, steps in only for safety, and counts why."""

from __future__ import annotations

import itertools
import math

import pytest

from lira_hw import config as config_mod
from lira_hw.interfaces import Twist
from sim.gamepad import TeacherGamepad, UserParams
from sim.physics import SimWorld
from sim.world import QUICK_LENGTH

NAMES = ("novice", "lidar", "camera")
CREEP = Twist(0.06, 0.0)  # what a robot that asks does: slow down


@pytest.fixture
def pad():
    config = config_mod.load(None, ["sim.world=paper-course", f"sim.length={QUICK_LENGTH}"])
    world = SimWorld.from_config(config)
    with TeacherGamepad.from_config(config, world=world) as pad:
        yield pad
    world.close()


def tick(pad: TeacherGamepad, robot=None, *, wheels: bool = True, **decision) -> tuple[bool, bool]:
    """One control period as the loop runs it: the user may lift the robot between periods, the pad
    is read, the teach node decides (``decision``, seen by the pad at its next read), the robot
    executes the stick's action while blue is held and ``robot`` (default: creep on) otherwise
    (nothing at all with ``wheels`` False: wheels that are stuck). Returns (blue, green) of this read."""
    world = pad.world
    pad.lift_if_stuck()
    truth = world.ground_truth()
    state = pad.read()
    if decision:
        pad.observe_decision(truth.stamp, **decision)
    if state.deadman:
        command = Twist(state.linear * pad.params.max_linear, state.angular * pad.params.max_angular)
    else:
        command = robot(truth) if callable(robot) else (robot or CREEP)
    if not wheels:
        command = Twist()
    pad.observe_command(command)
    world.command = command
    world.step()
    return state.deadman, state.long_term


def decision(queried: bool, lidar: Twist, camera: Twist, long_term: str = "", source: str = "") -> dict:
    actions = (Twist(), lidar, camera)
    return {
        "queried": queried,
        "names": NAMES,
        "linear": [a.linear for a in actions],
        "angular": [a.angular for a in actions],
        "long_term": long_term,
        "source": source or ("none" if queried else "novice"),
    }


STANDING = Twist(0.0, 1.0), Twist(0.0, -1.0)  # two experts that would turn on the spot, both ways


def place(pad: TeacherGamepad, progress: float, offset: float = 0.0) -> None:
    """The robot on the course at ``progress``, ``offset`` left of the line, heading along it."""
    line = pad.world.spec.line
    (x, y), heading = line.points_at(progress), float(line.heading_at(progress))
    pad.world.set_pose(x - offset * math.sin(heading), y + offset * math.cos(heading), heading)


def test_pad_leaves_the_robot_alone_while_all_goes_well(pad):
    follow = pad.planner.desired_action
    assert [tick(pad, follow) for _ in range(20)] == [(False, False)] * 20
    assert pad.interventions == {}


def test_asked_it_reacts_after_its_delay_and_corrects_briefly_without_a_habitual_hold(pad):
    held = []
    for _ in range(8):  # the robot asks until the user takes the pad, then no more
        blue, _ = tick(pad, **decision(not any(held), *STANDING))
        held.append(blue)
    # the query stands from t = 0; reaction 0.4 s: blue at t = 0.4 s, for the correction's 0.4 s, and
    # let go as soon as the robot is on a safe course (it is: on the line, heading along it)
    assert held[:5] == [False, False, True, True, False]
    assert pad.interventions == {"asked": 1} and pad.corrected_ticks == {"asked": 2}


def test_asked_it_selects_the_expert_that_does_what_it_would_and_lets_go_of_blue_once_followed(pad):
    world = pad.world
    wrong = Twist(0.05, -2.0)

    def mine() -> Twist:
        return pad.planner.desired_action(world.ground_truth())

    states = [tick(pad, **decision(True, mine(), wrong)) for _ in range(3)]
    assert states == [(False, False), (False, False), (True, True)]  # blue and green after 0.4 s
    # LIRA picked the LiDAR expert (closest to the correction): blue is let go, green stays held
    follow = lambda t: mine()  # noqa: E731
    assert tick(pad, follow, **decision(False, mine(), wrong, long_term="lidar")) == (True, True)
    assert tick(pad, follow, **decision(False, mine(), wrong, long_term="lidar")) == (False, True)
    assert tick(pad, follow, **decision(False, mine(), wrong, long_term="lidar")) == (False, True)
    # the expert goes its own way: the user lets go of green too
    assert tick(pad, follow, **decision(False, wrong, wrong, long_term="lidar")) == (False, True)
    assert tick(pad, follow, **decision(False, wrong, wrong, long_term="lidar")) == (False, False)
    assert pad.interventions == {"asked": 1}


def test_green_is_for_one_expert_only_and_never_for_the_novice(pad):
    world = pad.world
    mine = pad.planner.desired_action(world.ground_truth())
    both = decision(True, mine, mine)
    both["linear"][0], both["angular"][0] = mine.linear, mine.angular  # the novice agrees too
    assert [tick(pad, **both) for _ in range(3)][-1] == (True, False)  # a plain correction


def test_off_its_own_path_but_safe_the_robot_is_left_alone(pad):
    place(pad, 2.0, offset=0.4)  # the planned path is the line here; 0.4 m beside it is still the course
    along = lambda truth: Twist(0.2, 0.0)  # noqa: E731
    assert not any(tick(pad, along)[0] for _ in range(8))
    assert pad.interventions == {}


def test_it_steps_in_for_a_collision_it_sees_coming(pad):
    o = pad.world.spec.obstacles[0]
    s_o = pad.world.spec.line.project(o.x, o.y).progress
    place(pad, s_o - 0.55)
    straight = lambda truth: Twist(0.2, 0.0)  # noqa: E731
    held, reasons = [], []
    for _ in range(4):
        held.append(tick(pad, straight, **decision(False, *STANDING, source="expert:camera"))[0])
        reasons.append(pad.reason)
    # the command is seen from t = 0.2 s (executed after the first read); 0.4 s later it steps in
    assert held == [False, False, False, True] and reasons[-1] == "safety"
    assert pad.world.ground_truth().collisions == 0
    assert pad.interventions == {"safety": 1}
    assert pad.unasked_over == {"expert:camera": 1}  # over whom it stepped in


def test_it_steps_in_when_the_robot_leaves_the_course_and_lets_go_once_it_is_back(pad):
    place(pad, 2.0, offset=-0.7)  # beyond teacher.course_limit (0.6 m)
    straight = lambda truth: Twist(0.2, 0.0)  # noqa: E731
    held = [tick(pad, straight)[0] for _ in range(40)]
    assert held[:3] == [False, False, True]
    first_free = held.index(False, 2)
    assert all(held[2:first_free]) and first_free < 30
    assert pad.interventions["safety"] >= 1 and set(pad.interventions) == {"safety"}


def test_it_steps_in_when_the_robot_stalls(pad):
    stopped = lambda truth: Twist()  # noqa: E731
    held, reasons = [], []
    for _ in range(20):
        held.append(tick(pad, stopped)[0])
        reasons.append(pad.reason)
    # no progress for teacher.stall (3 s), then the reaction time (0.4 s): t = 3.4 s is tick 17
    assert held.index(True) == 17 and reasons[17] == "stall"
    assert pad.interventions == {"stall": 1}


def test_a_query_from_a_teach_node_gone_quiet_is_not_answered(pad):
    world = pad.world
    pad.observe_decision(world.ground_truth().stamp, **decision(True, *STANDING))
    held = [tick(pad)[0] for _ in range(5)]  # no further decisions: the query is stale after 0.3 s
    assert held == [False] * 5 and pad.interventions == {}


def test_user_params_come_from_config():
    config = config_mod.load(None, ["teacher.reaction=0.6", "teacher.course_limit=0.5"])
    user = UserParams.from_config(config)
    assert user.reaction == 0.6 and user.course_limit == 0.5
    assert UserParams.from_config(config_mod.defaults()) == UserParams()


@pytest.mark.parametrize(("name", "seed"), [("paper-course", 1), ("paper-course", 4), ("line", 2)])
def test_the_user_never_takes_the_pad_from_its_own_driving(name, seed):
    config = config_mod.load(None, [f"sim.world={name}", f"sim.length={QUICK_LENGTH}", f"sim.seed={seed}"])
    with SimWorld.from_config(config) as world, TeacherGamepad.from_config(config, world=world) as pad:
        while not world.ground_truth().done and world.clock() < 300:
            action = pad.planner.desired_action(world.ground_truth())
            pad.observe_command(action)
            assert not pad.read().deadman, pad.reason
            world.command = action
            world.step()
        assert world.ground_truth().done and pad.interventions == {}


def beside_an_obstacle_facing_back(pad: TeacherGamepad) -> None:
    """The robot 0.2 m to the left of the second obstacle, facing back along the course: the path it
    should take lies behind it, and the aim point swaps sides as it turns (a short aim while the
    obstacle is ahead, a long one once it is not)."""
    o = pad.world.spec.obstacles[1]
    pad.world.set_pose(o.x, o.y + o.radius + 0.2, math.pi)


def test_the_turn_that_flip_flopped_beside_an_obstacle_now_keeps_its_direction_and_gets_going(pad):
    world, planner = pad.world, pad.planner
    beside_an_obstacle_facing_back(pad)
    start = world.ground_truth().progress
    plain = []  # the plain pursuit, followed without memory: the livelock the user had
    for _ in range(10):
        plain.append(planner.desired_action(world.ground_truth()))
        world.command = plain[-1]
        world.step()
    assert all(a.linear == 0.0 and a.angular * b.angular < 0 for a, b in itertools.pairwise(plain))
    assert abs(world.ground_truth().progress - start) < 0.01  # it wiggled in place

    beside_an_obstacle_facing_back(pad)
    spins, progress = [], []
    for _ in range(60):  # asked on every tick: the user takes the pad after its reaction time, stays on
        blue, _ = tick(pad, Twist(), **decision(True, *STANDING))
        truth = world.ground_truth()
        progress.append(truth.progress)
        if blue and pad._command.linear == 0.0:
            spins.append(math.copysign(1.0, pad._command.angular))
    assert spins and len(set(spins)) == 1  # one direction of turn, not a flip every tick
    assert max(progress) > start + 0.5  # progress resumed: it went round and on along the course
    assert world.ground_truth().collisions == 0 and pad.resets == 0


def test_held_without_progress_for_reset_after_the_user_lifts_the_robot_back_onto_the_course(pad):
    world, reset_after = pad.world, pad.user.reset_after
    place(pad, 2.0, offset=0.3)
    held = []
    for _ in range(200):  # the wheels are stuck: nothing the user does moves the robot
        held.append(tick(pad, wheels=False)[0])  # the lift comes before the read, within tick()
        if pad.resets:
            break
    # it steps in for the stall (3 s, plus its reaction time), corrects, lets go (the robot is on a
    # safe course), steps in again for the stall that still stands, ... and once it has held blue
    # reset_after seconds in all, it lifts the robot between two periods: onto its path, heading
    # along it, clear of every obstacle
    assert held.index(True) == round((pad.user.stall + pad.user.reaction) / world.period)
    assert sum(held) == round(reset_after / world.period) and held[-2]
    truth = world.ground_truth()
    lateral, heading = pad.planner.tracking_error(truth)
    assert abs(lateral) < 0.01 and abs(heading) < 0.1 and truth.clearance > pad.user.collision_margin
    assert truth.progress == pytest.approx(2.0, abs=0.1)
    # a reset teaches nothing and starts afresh: the pad is let go, and no stall is due at once
    assert not held[-1] and not tick(pad, wheels=False)[0] and not pad.reason
    assert pad.resets == 1 and set(pad.interventions) == {"stall"}
