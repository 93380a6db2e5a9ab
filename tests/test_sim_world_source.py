"""The PyBullet world feeding the wire-level emulators: the real RPLiDAR driver sees the simulated wall."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.emulators.rplidar_device import RPLidarEmulator
from drivers.rplidar import RPLidar
from sim.physics import SimWorld
from sim.world import Obstacle, WorldSpec
from sim.world_source import WorldSource

WALL = 1.5


@pytest.fixture
def source():
    wall = Obstacle(WALL + 0.05, 0.0, "box", length=0.1, width=6.0, height=1.0)
    with SimWorld(WorldSpec("wall", 0, ((0.0, 0.0), (20.0, 0.0)), (wall,), painted=False)) as world:
        yield WorldSource(world)


def test_real_rplidar_driver_reads_the_simulated_wall_over_a_pty(source):
    with RPLidarEmulator(source, model="a2", scan_hz=25) as emu, RPLidar(emu.port, timeout=0.3) as lidar:
        scan = lidar.read(2.0)
    ahead = np.abs(scan.angles) < np.radians(40)
    assert ahead.sum() > 60
    assert np.max(np.abs(scan.ranges[ahead] - WALL / np.cos(scan.angles[ahead]))) < 0.01
    assert np.all(np.isinf(scan.ranges[np.abs(scan.angles) > np.radians(120)]))  # nothing behind


def test_world_source_moves_the_robot_and_reads_its_infrared_rangers(source):
    assert source.sensor_ranges() == {"fl": 0.9, "fr": 0.9, "rl": 0.9, "rr": 0.9}  # the wall is out of reach
    for _ in range(400):
        source.step(0.01, 0.2, 0.0)  # 4 s in steps shorter than a substep
    assert source.world.pose[0] == pytest.approx(0.8, abs=1e-9)
    assert source.velocity() == (0.2, 0.0)
    ir, front = source.sensor_ranges(), WALL - 0.8 - source.world.robot.length / 2
    assert ir["fl"] == pytest.approx(front, abs=0.01) and ir["fr"] == pytest.approx(front, abs=0.01)
    assert ir["rl"] == ir["rr"] == 0.9  # nothing behind
    assert source.ranges(np.array([0.0]))[0] == pytest.approx(WALL - 0.8, abs=0.01)
