"""The PyBullet world and its devices: LiDAR, floor camera, collisions, watchdog, exact repetition."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from lira_hw import backends
from lira_hw import config as config_mod
from lira_hw.errors import ConfigError
from lira_hw.interfaces import Twist
from sim.devices import SimBase, SimCamera, SimLidar
from sim.physics import SimWorld
from sim.world import Obstacle, WorldSpec, make_world

STRAIGHT = ((0.0, 0.0), (20.0, 0.0))
# Tick 2 of a learned novice's lap on paper-course seed 1: with the robot's own box in the render, the
# corners of its front top edge (where the camera sits) fell on the camera plane and TinyRenderer
# rasterised for minutes (a 1471 s lap); the exact floats matter, the rounding decides.
BODY_EDGE_POSE = (0.04428004881024531, 0.021103197655211518, 0.635153001928859)


def wall_world(distance: float) -> WorldSpec:
    """A straight unpainted route and a 6 m wide wall whose near face is ``distance`` m ahead."""
    wall = Obstacle(distance + 0.05, 0.0, "box", length=0.1, width=6.0, height=1.0)
    return WorldSpec("wall", 0, STRAIGHT, (wall,), painted=False)


@pytest.mark.parametrize("distance", [0.5, 1.0, 2.37, 7.5])
def test_lidar_range_to_a_wall_is_right_within_1_cm(distance):
    with SimWorld(wall_world(distance)) as world, SimLidar(world) as lidar:
        scan = lidar.read()
    assert len(scan.ranges) == 130
    assert math.degrees(scan.angles[0]) == pytest.approx(-65.0)
    assert math.degrees(scan.angles[-1]) == pytest.approx(65.0)
    on_wall = np.abs(distance * np.tan(scan.angles)) < 2.9
    expected = distance / np.cos(scan.angles[on_wall])
    assert np.max(np.abs(scan.ranges[on_wall] - expected)) < 0.01
    assert np.all(np.isinf(scan.ranges[~on_wall]) | (np.abs(distance * np.tan(scan.angles[~on_wall])) < 3.1))


def test_lidar_misses_are_inf_and_hits_lie_within_the_sensor_range():
    with SimWorld(wall_world(11.0)) as world:
        scan = world.scan()
    hits = np.isfinite(scan.ranges)
    assert hits.any() and (~hits).any()
    assert np.all((scan.ranges[hits] >= scan.range_min) & (scan.ranges[hits] <= scan.range_max))
    assert np.all(scan.intensities[~hits] == 0)
    # beams whose wall hit would be farther than range_max are misses
    assert np.all(np.isinf(scan.ranges[11.0 / np.cos(scan.angles) > scan.range_max]))


def test_a_simulated_lidar_narrower_than_the_policys_scan_is_refused_with_both_keys():
    config = config_mod.defaults().with_overrides({"observation.lidar_fov_deg": 360.0})
    with pytest.raises(ConfigError, match=r"sim\.lidar_fov_deg.*observation\.lidar_fov_deg"):
        SimWorld.from_config(config)
    wide = config.with_overrides({"sim.lidar_fov_deg": 360.0, "sim.lidar_beams": 360})
    with SimWorld.from_config(wide) as world:  # the whole way round: returns from behind the robot too
        scan = world.scan()
    assert np.ptp(scan.angles) > np.radians(350)


def test_lidar_sees_obstacles_but_not_the_painted_line():
    world_spec = make_world("line", 0)
    with SimWorld(world_spec) as world:
        assert np.all(np.isinf(world.scan().ranges))


def test_camera_is_dark_on_the_line_and_light_elsewhere():
    with SimWorld(make_world("paper-course", 0)) as world, SimCamera(world) as camera:
        on_line = camera.read().image
        world.set_pose(1.5, 0.8, math.pi / 2)  # 0.8 m left of the lead-in, facing away from it
        off_line = camera.read().image
    assert on_line.shape == (32, 32) and on_line.dtype == np.uint8
    near, edges = on_line[16:, 14:18], np.hstack([on_line[:, :6], on_line[:, -6:]])
    assert near.max() < 40  # the line fills the middle of the near half ...
    assert (on_line[:, 12:20] < 40).any(axis=1).all()  # ... and runs through every row
    assert edges.min() > 180
    assert off_line.min() > 180


def test_camera_cannot_tell_an_obstacle_from_the_line():
    spec = make_world("paper-course", 0)
    first = spec.obstacles[0]
    s = spec.line.project(first.x, first.y).progress - first.length / 2 - 0.35
    (x, y), yaw = spec.line.points_at(s), float(spec.line.heading_at(s))
    with SimWorld(spec) as world:
        line = world.image().image
        world.set_pose(x, y, yaw)
        image = world.image().image
        scan = world.scan()
    dark = image < 60
    assert dark.mean() > 0.3  # the obstacle fills much of the view ...
    assert set(np.unique(image[dark])) == set(np.unique(line[line < 60]))  # ... in the line's black
    assert np.min(scan.ranges) < 0.6  # and the LiDAR sees it close ahead


def test_camera_renders_the_pose_that_hung_with_the_line_where_it_lies(tmp_path):
    # in a child process, so that a hanging render fails the test instead of stalling the suite
    render = f"""
import numpy as np
from sim.physics import SimWorld
from sim.world import make_world
x, y, yaw = {BODY_EDGE_POSE!r}
with SimWorld(make_world("paper-course", 1)) as world:
    world.set_pose(x, y, yaw)
    image = world.image().image
    world.set_pose(x, y, yaw + 1e-4)  # a hair away: the same view
    np.save({str(tmp_path / "images.npy")!r}, np.stack([image, world.image().image]))
"""
    try:
        subprocess.run([sys.executable, "-c", render], check=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("the camera render at the robot's body edge hung")
    image, beside = np.load(tmp_path / "images.npy")
    # heading 36 degrees left of the lead-in line, the line is a dark wedge in the near right corner
    assert (image[16:, -1] < 40).all() and (image[-5:, -4:] < 40).all()
    assert (image[:, :24] > 180).all() and (image[:16] > 180).all()
    assert np.array_equal(image, beside)


# Poses of a No Expert teaching lap on paper-course seed 0 where the same body edge made the render
# an all-black frame (3 of 5768 ticks): the camera expert and the novice were shown a dark image.
BLACK_FRAME_POSES = [
    (11.93903580360766, 2.499278727256682, -1.5340364379167513),
    (12.838960173508092, 2.10746754626608, 0.6865614084997588),
    (21.437149913251915, 0.4343580738600933, 1.1227619063243268),
]


def test_camera_never_shows_a_black_frame_where_its_body_edge_once_gave_one():
    with SimWorld(make_world("paper-course", 0)) as world:
        for pose in BLACK_FRAME_POSES:
            world.set_pose(*pose)
            image = world.image().image
            assert (image > 180).mean() > 0.5, pose  # mostly the light floor, as in every other tick


def test_driving_into_an_obstacle_is_a_collision_and_the_body_stops_at_it():
    with SimWorld(wall_world(1.0)) as world:
        world.command = Twist(0.2, 0.0)
        for _ in range(30):  # 6 s at 0.2 m/s: 1.2 m, more than the way to the wall
            world.step()
        truth = world.ground_truth()
        assert truth.collision and truth.collisions == 1
        assert truth.x == pytest.approx(1.0 - world.robot.length / 2, abs=0.01)
        assert truth.clearance < 0.01
        world.command = Twist(-0.2, 0.0)
        world.step()
        world.step()
        truth = world.ground_truth()
        assert not truth.collision and truth.collisions == 1 and truth.clearance > 0.05
        world.command = Twist(0.2, 0.0)
        for _ in range(5):
            world.step()
        assert world.ground_truth().collisions == 2


def test_sim_base_watchdog_stops_on_the_sim_clock():
    config = config_mod.load(None, ["base.cmd_timeout=0.5"])
    with SimWorld(wall_world(5.0)) as world, SimBase.from_config(config, world=world) as base:
        assert base.drive(1.0, 9.0) == Twist(0.2, math.radians(210.0))  # clipped to the limits
        base.drive(0.2, 0.0)
        for _ in range(5):
            world.step()
        assert base.last_command == Twist()
        # stopped once the command was older than 0.5 s: 26 substeps of 20 ms at 0.2 m/s
        assert world.ground_truth().x == pytest.approx(0.2 * 0.52, abs=1e-9)
        assert base.odometry().x == pytest.approx(0.2 * 0.52, abs=1e-9)


def run_commands(spec: WorldSpec, noise: float, n: int = 60) -> list[tuple]:
    """Drive seeded random commands; every sensor reading and the truth at each tick."""
    rng = np.random.default_rng(11)
    out = []
    with SimWorld(spec, odom_noise=noise) as world:
        for _ in range(n):
            world.command = Twist(float(rng.uniform(0, 0.2)), float(rng.uniform(-2, 2)))
            world.step()
            scan, image, odom, truth = world.scan(), world.image(), world.odometry(), world.ground_truth()
            out.append((scan.ranges.tobytes(), image.image.tobytes(), odom, truth))
    return out


def test_same_seed_and_commands_repeat_bit_for_bit_another_seed_differs():
    spec = make_world("paper-course", 3)
    a = run_commands(spec, noise=0.05)
    b = run_commands(make_world("paper-course", 3), noise=0.05)
    assert a == b
    c = run_commands(make_world("paper-course", 4), noise=0.05)
    assert [t[1] for t in a] != [t[1] for t in c]
    odom, truth = a[-1][2], a[-1][3]
    assert (odom.x, odom.y) != (truth.x, truth.y)  # the odometry noise is there, and seeded


def test_sim_backend_opens_every_device_kind():
    config = config_mod.load(None, ["sim.world=line", "sim.length=10"])
    for kind in ("base", "lidar", "camera", "gamepad"):
        with backends.open_device("sim", kind, config) as device:
            assert device.kind == kind
            if kind != "base":
                assert device.read() is not None


def test_camera_sees_the_white_line_in_the_empty_corridor_and_the_lidar_its_walls():
    spec = make_world("corridor-empty", 0)
    with SimWorld(spec) as world, SimCamera(world) as camera:
        on_line = camera.read().image
        scan = world.scan()
        world.set_pose(1.5, 0.15, 0.0)  # 0.15 m left of the line, heading along it
        aside = camera.read().image
    near, floor = on_line[16:, 14:18], on_line[16:, :6]
    assert near.min() > 200 and floor.max() < 120  # a white line in the middle, dark floor beside it
    assert (on_line[:, 12:20] > 200).any(axis=1).all()  # ... through every row
    bright = np.nonzero(aside[16:] > 200)[1]
    assert bright.size and bright.min() > 16  # the line now on the right of the view
    # the walls 1 m either side: the outermost beams (65 degrees off ahead) hit them at 1/sin(65)
    assert scan.ranges[0] == pytest.approx(1.0 / math.sin(math.radians(65.0)), abs=0.02)
    assert scan.ranges[-1] == pytest.approx(1.0 / math.sin(math.radians(65.0)), abs=0.02)


def test_driving_into_a_corridor_wall_is_a_collision():
    with SimWorld(make_world("corridor-empty", 0)) as world:
        world.set_pose(1.5, 0.0, math.pi / 2)  # facing the left wall, 1 m away
        world.command = Twist(0.2, 0.0)
        for _ in range(30):
            world.step()
        truth = world.ground_truth()
    assert truth.collisions == 1 and truth.clearance < 0.01
    assert truth.y == pytest.approx(1.0 - world.robot.length / 2, abs=0.01)
