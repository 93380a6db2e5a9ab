"""The teacher alone at the wheel, in-process: it drives a world by its planned path, tick by tick.

Used for the experts' demonstrations and for checking the planner; no bus, no gamepad.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from lira_hw.interfaces import Frame, Scan, Twist
from sim.physics import GroundTruth, SimWorld
from sim.planner import Planner


@dataclass(frozen=True)
class DriveResult:
    """How a run went: ticks, sim and wall time, RMS and largest distance to the centre line, collisions."""

    ticks: int
    sim_time: float
    wall_time: float
    rms_distance: float
    max_distance: float
    min_clearance: float
    collisions: int
    done: bool


def drive(
    world: SimWorld,
    planner: Planner,
    *,
    max_ticks: int | None = None,
    on_tick: Callable[[GroundTruth, Scan, Frame, Twist], None] | None = None,
) -> DriveResult:
    """Let the planner alone drive ``world`` in-process until the course is done (or ``max_ticks``).

    Each tick renders the sensors as the robot would see them and passes them with the teacher's
    action to ``on_tick`` (demonstrations for behavioural cloning). Without ``max_ticks`` it gives
    up after four times the course's length at the planner's speed.
    """
    if max_ticks is None:
        max_ticks = int(4 * world.spec.length / (planner.params.speed * world.period))
    start = time.perf_counter()
    distances: list[float] = []
    clearance, ticks = math.inf, 0
    truth = world.ground_truth()
    while not truth.done and ticks < max_ticks:
        scan, frame = world.scan(), world.image()
        action = planner.desired_action(truth)
        if on_tick is not None:
            on_tick(truth, scan, frame, action)
        distances.append(truth.distance)
        clearance = min(clearance, truth.clearance)
        world.command = action
        world.step()
        ticks += 1
        truth = world.ground_truth()
    d = np.asarray(distances or [0.0])
    return DriveResult(
        ticks=ticks,
        sim_time=truth.stamp,
        wall_time=time.perf_counter() - start,
        rms_distance=float(np.sqrt(np.mean(d**2))),
        max_distance=float(np.max(np.abs(d))),
        min_clearance=clearance,
        collisions=truth.collisions,
        done=truth.done,
    )
