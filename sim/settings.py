"""The simulator's settings, ``[sim]``, and the scripted teacher's, ``[teacher]``: declared here once,
beside the code that reads them, and registered with the config (the ``lira_hw.settings`` entry
points in pyproject.toml), which loads, merges and checks them with the core's sections.
"""

from __future__ import annotations

from lira_hw.config import Key, non_negative, positive
from sim.world import WORLDS

SIM: dict[str, Key] = {
    "world": Key(
        "paper-course",
        "world layout",
        choices=tuple(WORLDS),
    ),
    "seed": Key(0, "world layout seed", non_negative),
    "lockstep": Key(True, "step only when the tick's cmd_vel came (else follow the wall clock)"),
    "step_timeout": Key(1.0, "in lockstep, step anyway after this long without cmd_vel [s]", positive),
    "gui": Key(False, "show the PyBullet window"),
    "odom_noise": Key(0.0, "relative noise on wheel odometry", non_negative),
    "length": Key(
        0.0,
        "course length [m]; 0: the world's own (line 60, forest 40, paper-course 120, corridor 24)",
        non_negative,
    ),
    "obstacles": Key(
        -1,
        "obstacle count; -1: the world's own (paper-course 21 per 120 m, corridor 3)",
        lambda v: None if v >= -1 else "must be >= -1",
    ),
    "obstacle_size": Key(0.3, "nominal obstacle width [m]; each varies by +-20% with the seed", positive),
    "line_width": Key(0.08, "width of the painted line [m]", positive),
    "substeps": Key(10, "physics substeps (collision checks) per control period", positive),
    "lidar_beams": Key(130, "beams of the simulated LiDAR", positive),
    "lidar_fov_deg": Key(130.0, "field of view of the simulated LiDAR, centred ahead [deg]", positive),
    "lidar_range_min": Key(0.15, "shortest range of the simulated LiDAR [m]", positive),
    "camera_pitch_deg": Key(
        40.0, "the simulated camera looks down at the floor this steeply [deg]", positive
    ),
    "camera_fov_deg": Key(75.0, "field of view of the simulated camera [deg]", positive),
}

TEACHER: dict[str, Key] = {
    "demo_length": Key(
        15.0,
        "an expert's first demonstration covers this much of its world [m] (0: all of it)",
        non_negative,
    ),
    "demo_push_every": Key(
        8.0,
        "experts' first demonstrations: push the robot off its path this often (seeded; 0: never), so "
        "that they show views away from it and the way back [s]",
        non_negative,
    ),
    "speed": Key(0.2, "the scripted teacher's cruise speed [m/s]", positive),
    "lookahead": Key(0.45, "pure-pursuit lookahead along the planned path [m]", positive),
    "clearance": Key(0.2, "gap the teacher keeps between the robot's side and an obstacle [m]", positive),
    "ramp": Key(1.3, "length of the swerve to and from an obstacle's passing offset [m]", positive),
    "reaction": Key(
        0.4, "the scripted user steps in this long after the robot asks or danger shows [s]", non_negative
    ),
    "correction": Key(0.4, "a correction of the scripted user lasts at least this long [s]", positive),
    "horizon": Key(1.5, "the scripted user steps in for a collision predicted this far ahead [s]", positive),
    "collision_margin": Key(
        0.05, "a predicted gap to an obstacle below this counts as a collision [m]", non_negative
    ),
    "course_limit": Key(
        0.6, "the scripted user steps in when the robot is this far from the centre line [m]", positive
    ),
    "stall": Key(
        3.0, "the scripted user steps in after this long without progress along the course [s]", positive
    ),
    "agree_tol": Key(
        0.25, "asked, the user holds green for the one expert this close to it (normalised)", positive
    ),
    "release_tol": Key(
        0.5, "the user lets go of green once that expert is this far from it (normalised)", positive
    ),
    "reset_after": Key(
        8.0,
        "the scripted user lifts the robot back onto the course after holding blue this long "
        "without progress (a reset; the lap fails) [s]",
        positive,
    ),
    "distance_tol": Key(0.25, "camera expert's training: take over when this far off the line [m]", positive),
    "heading_tol_deg": Key(
        45.0, "camera expert's training: take over when the heading is this far off [deg]", positive
    ),
    "min_clearance": Key(
        0.1,
        "experts' training: take over when the robot comes this close to an obstacle [m]",
        non_negative,
    ),
    "command_tol": Key(
        0.5, "camera expert's training: take over when the command is this far off (normalised)", positive
    ),
    "patience": Key(
        0.6, "camera expert's training: a wrong command must last this long first [s]", non_negative
    ),
    "hold": Key(
        1.0, "camera expert's training: once in control, keep it at least this long [s]", non_negative
    ),
}
