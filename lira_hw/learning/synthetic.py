"""Sample demonstrations without a simulator: LiDAR views of an obstacle forest, camera views of a line.

For the latent-size sweep, the benchmark and the tests. Scans and frames go through the real
``lidar_view``/``camera_view``; the actions come from a simple rule (steer away from the nearest
obstacle ahead; steer back onto the line), which is enough to give the GPs a learnable mapping.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lira_hw.interfaces import Frame, Scan
from lira_hw.learning.observation import camera_view, lidar_view


def lidar_demos(n: int, config: Mapping[str, Any], rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` LiDAR views (n x beams) of random obstacle forests and the actions (n x 2) [m/s, rad/s]."""
    max_v, max_w = float(config["base"]["max_linear"]), float(config["base"]["max_angular"])
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    directions = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    views, actions = [], []
    for _ in range(n):
        count = int(rng.integers(0, 6))
        centres = np.stack([rng.uniform(0.2, 3.5, count), rng.uniform(-2.0, 2.0, count)], axis=1)
        radii = rng.uniform(0.08, 0.35, count)
        ranges = np.full(len(angles), np.inf)
        for centre, radius in zip(centres, radii, strict=True):
            along = directions @ centre
            miss2 = centre @ centre - along**2
            hit = (along > 0) & (miss2 < radius**2)
            dist = along - np.sqrt(np.maximum(radius**2 - miss2, 0.0))
            ranges = np.where(hit & (dist > 0.05), np.minimum(ranges, dist), ranges)
        ranges += rng.normal(0.0, 0.01, len(ranges))
        scan = Scan(stamp=0.0, angle_min=-math.pi, angle_increment=2 * math.pi / 360, ranges=ranges)
        # Steer toward the side with more room, harder the closer the nearest obstacle ahead.
        ahead = np.abs(angles) < math.radians(40)
        room = np.minimum(ranges, 3.0)
        balance = (room[ahead & (angles > 0)].mean() - room[ahead & (angles < 0)].mean()) / 3.0
        danger = float(np.clip((1.2 - np.min(ranges[ahead])) / 1.0, 0.0, 1.0))
        action = [max_v * (1.0 - 0.7 * danger), float(np.clip(4 * balance, -1, 1)) * danger * 0.8 * max_w]
        views.append(lidar_view(scan, config))
        actions.append(action)
    return np.array(views), np.array(actions)


def camera_demos(
    n: int, config: Mapping[str, Any], rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` camera views (n x size x size) of a dark line on a light floor and the actions (n x 2)."""
    max_v, max_w = float(config["base"]["max_linear"]), float(config["base"]["max_angular"])
    height, width = 48, 64
    rows, cols = np.mgrid[0:height, 0:width]
    views, actions = [], []
    for _ in range(n):
        offset, heading = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6)
        # Line centre at each image row (bottom row = closest to the robot), in [-1, 1] of the width.
        centre = offset + heading * (1.0 - rows / (height - 1))
        dist = np.abs(cols / (width - 1) * 2 - 1 - centre)
        floor = rng.uniform(170, 230)
        image = np.where(dist < 0.12, rng.uniform(10, 50), floor) + rng.normal(0, 6, (height, width))
        rgb = np.clip(np.repeat(image[..., None], 3, axis=2), 0, 255).astype(np.uint8)
        views.append(camera_view(Frame(stamp=0.0, image=rgb), config))
        steer = float(np.clip(-(1.2 * offset + 0.8 * heading), -1.0, 1.0))
        actions.append([max_v * (1.0 - 0.4 * abs(steer)), steer * 0.6 * max_w])
    return np.array(views), np.array(actions)


def save_synthetic_set(path: Path, config: Mapping[str, Any], demos: int = 150, seed: int = 0) -> Path:
    """A policy set at ``path``: LiDAR and camera experts cloned from synthetic demonstrations, an empty
    novice. For tests and benchmarks that need experts without a simulator run (fitting imports TF)."""
    from lira_hw.learning.policy import make_novice, train_expert
    from lira_hw.learning.policy_set import save_policy_set

    rng = np.random.default_rng(seed)
    experts = [
        train_expert("lidar", *lidar_demos(demos, config, rng), config),
        train_expert("camera", *camera_demos(demos, config, rng), config),
    ]
    return save_policy_set(path, experts, make_novice(experts, config), config)
