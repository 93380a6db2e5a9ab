"""The experts' demonstrators act on their expert's view alone: equal views get equal commands, and the
camera's gives no label while no line is in view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.interfaces import Twist
from lira_hw.learning.observation import camera_view, lidar_view
from sim.physics import SimWorld
from sim.sight import line_in_view
from sim.world import Obstacle, WorldSpec, make_world
from tools.teaching.demonstrators import ScanAvoider, ViewLineFollower
from tools.teaching.experts import Demonstrations, _drive_round
from tools.teaching.pushes import Pushes

CONFIG = config_mod.defaults()


def _forest(obstacle: tuple[float, float]) -> WorldSpec:
    """A straight unpainted route along x with one pole."""
    centre = tuple((0.1 * i, 0.0) for i in range(200))
    pole = Obstacle(*obstacle, shape="cylinder", length=0.3, width=0.3, height=0.5)
    return WorldSpec("forest", 0, centre, (pole,), painted=False)


def _scan_and_command(spec: WorldSpec, pose: tuple[float, float, float]):
    with SimWorld.from_config(CONFIG, spec) as world:
        world.set_pose(*pose)
        truth, view = world.ground_truth(), lidar_view(world.scan(), CONFIG)
        demo = ScanAvoider(world, CONFIG)
        return view, demo.label(truth, view), demo.drive(truth, view), demo.shepherd(truth, view)


@pytest.mark.parametrize("ahead", [0.8, 2.3])  # the pole in the corridor ahead, or beyond the lookahead
def test_the_same_scan_at_two_poses_of_the_forest_gets_the_same_command(ahead):
    # the same pole, the same way ahead of the robot: on the route heading along it, and 1 m off the
    # route heading 0.4 rad away from it, where a route-following demonstrator would turn back
    yaw, reach = 0.4, ahead + 0.05  # to the pole's centre
    pole_b = (4.0 + reach * math.cos(yaw), 1.0 + reach * math.sin(yaw))
    view_a, label_a, drive_a, shepherd_a = _scan_and_command(_forest((4.0 + reach, 0.0)), (4.0, 0.0, 0.0))
    view_b, label_b, drive_b, shepherd_b = _scan_and_command(_forest(pole_b), (4.0, 1.0, yaw))
    assert np.allclose(view_a, view_b, atol=1e-4)  # the same scan
    assert label_a.linear == pytest.approx(label_b.linear, abs=1e-4)  # as equal as the scans
    assert label_a.angular == pytest.approx(label_b.angular, abs=1e-4)
    assert drive_a == label_a and drive_b == label_b
    if ahead < 2.0:  # the pole is a threat: steer round it and slow down, no shepherd
        assert label_a.angular > 0.0 and label_a.linear < CONFIG["teacher"]["speed"]  # to its left
        assert shepherd_a == shepherd_b == 0.0
    else:  # a clear way: straight on; only the shepherd, never a label, turns back along the forest
        assert label_a.angular == 0.0 and label_a.linear == CONFIG["teacher"]["speed"]
        assert shepherd_a == 0.0 and shepherd_b < 0.0


def test_the_camera_demonstrator_labels_only_while_the_line_is_in_view():
    spec = make_world("line", 1000, length=12.0)
    with SimWorld.from_config(CONFIG, spec) as world:
        x, y, yaw = spec.start
        demo = ViewLineFollower(world, CONFIG)
        world.set_pose(x + 2.0, y + 1.5, yaw + math.pi / 2)  # beside the line, looking away from it
        truth = world.ground_truth()
        assert not line_in_view(spec, world.pose, world.camera)
        view = camera_view(world.image(), CONFIG)
        assert demo.label(truth, view) is None
        back = demo.drive(truth, view)  # it still brings the robot back, by the line it cannot see
        assert back.angular != 0.0
        data = Demonstrations()
        lap = _drive_round(world, demo, None, "camera", CONFIG, np.random.default_rng(0), data, None)
    # every label's view shows the line (dark pixels on the light floor); the ticks before it came
    # back into view were driven, not labelled
    assert lap.labels == len(data.views) > 0
    assert all((view < 0.4).sum() > 0 for view in data.views)
    assert len(lap.distances) > lap.labels


def test_the_camera_demonstrator_follows_the_line_it_sees():
    spec = make_world("line", 1000, length=12.0)
    with SimWorld.from_config(CONFIG, spec) as world:
        demo = ViewLineFollower(world, CONFIG)
        (x, y), yaw = spec.line.points_at(2.0), float(spec.line.heading_at(2.0))
        normal = np.array([-math.sin(yaw), math.cos(yaw)])  # to the line's left
        for side in (1.0, -1.0):  # the robot left of the line (the line to its right), then right of it
            world.set_pose(*(np.array([x, y]) + side * 0.1 * normal), yaw)
            label = demo.label(world.ground_truth(), camera_view(world.image(), CONFIG))
            assert label is not None and -side * label.angular > 0  # it turns toward the line


def test_an_approach_holds_course_at_the_pole_and_the_labels_stay_the_law_s():
    # the forest's first demonstration holds course at what lies ahead, as a policy following the line
    # into an obstacle would, until a seeded distance; every tick is labelled with the law's command
    spec = _forest((5.5, 0.0))  # 1.5 m ahead of the robot: in the corridor ahead from the start
    pushes = Pushes(1, approaches=True)  # the first approach at 8 s: 0.18 m/s until 0.51 m ahead
    limits = np.array([CONFIG["base"]["max_linear"], CONFIG["base"]["max_angular"]])
    with SimWorld.from_config(CONFIG, spec) as world:
        world.set_pose(4.0, 0.0, 0.0)
        demo = ScanAvoider(world, CONFIG)
        ahead, held = [], []
        for _ in range(80):  # until the next push, at 16 s
            truth = world.ground_truth()
            view = lidar_view(world.scan(), CONFIG)
            push = pushes.command(truth.stamp, limits, demo.ahead(view))
            ahead.append(demo.ahead(view))
            held.append(push is not None)
            world.command = (
                push if push is not None else Twist() if truth.stamp < 8.0 else demo.drive(truth, view)
            )
            world.step()
        data = Demonstrations()
        world.set_pose(4.0, 0.0, 0.0)
        _drive_round(world, demo, None, "lidar", CONFIG, np.random.default_rng(0), data, None, pushes)
    first = held.index(True)
    released = held.index(False, first)
    assert first == 40 and all(held[first:released])  # at 8 s of sim time (5 Hz), and held since
    assert 0.45 < ahead[released] <= 0.51 < ahead[released - 1] < ahead[first] < 2.0  # it closed in
    assert not any(held[released:])  # then the law drove: round the pole, which it passed
    assert not math.isfinite(ahead[-1])
    # a push that drives at the pole is never what is taught: each label is the law's for its scan
    assert data.views and all(
        np.allclose(action, _law(spec, view)) for view, action in zip(data.views, data.actions, strict=True)
    )


def _law(spec: WorldSpec, view: np.ndarray) -> tuple[float, float]:
    with SimWorld.from_config(CONFIG, spec) as world:
        label = ScanAvoider(world, CONFIG).label(world.ground_truth(), view)
    return label.linear, label.angular
