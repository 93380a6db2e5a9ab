"""The policies' view of the sensors: a fixed-size LiDAR vector and a small grayscale image, in [0, 1].

Both are computed on the teach node from bus messages (and offline from logs), so a policy sees the
same numbers on the robot, in the simulator and when relearning.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from lira_hw.imaging import policy_view
from lira_hw.interfaces import Frame, Scan


def lidar_view(scan: Scan, config: Mapping[str, Any]) -> np.ndarray:
    """``observation.lidar_beams`` ranges over the forward ``lidar_fov_deg``, right to left, in [0, 1].

    Each output beam is the nearest return within its angular bin (the closest obstacle wins, so a
    dense scan cannot hide a thin pole); a bin no beam falls in takes the nearest beam within one
    scan increment. Misses (inf, NaN, <= 0) and unseen bins read as ``lidar_range_max``, every range
    is clipped to it, and the result is divided by it.
    """
    obs = config["observation"]
    beams, fov = int(obs["lidar_beams"]), math.radians(float(obs["lidar_fov_deg"]))
    range_max = float(obs["lidar_range_max"])
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    ranges = np.where(np.isfinite(ranges) & (ranges > 0), ranges, range_max)
    np.minimum(ranges, range_max, out=ranges)
    angles = np.angle(np.exp(1j * scan.angles))  # wrapped to (-pi, pi]
    width = fov / beams
    pos = (angles + fov / 2) / width
    inside = (pos >= 0) & (pos <= beams)
    out = np.full(beams, np.inf)
    np.minimum.at(out, np.minimum(pos[inside].astype(np.intp), beams - 1), ranges[inside])
    empty = np.isinf(out)
    if empty.any() and len(ranges):
        centres = -fov / 2 + width * (np.flatnonzero(empty) + 0.5)
        gap = np.abs(np.angle(np.exp(1j * (angles[None, :] - centres[:, None]))))
        nearest = gap.argmin(axis=1)
        near = gap[np.arange(len(centres)), nearest] <= abs(scan.angle_increment) + 1e-9
        out[empty] = np.where(near, ranges[nearest], range_max)
    out[np.isinf(out)] = range_max
    return out / range_max


def camera_view(frame: Frame, config: Mapping[str, Any]) -> np.ndarray:
    """``observation.image_size`` square grayscale image in [0, 1] from a mono or RGB uint8 frame.

    The driver node's ``lira_hw.imaging.policy_view`` (gray, area-averaged, rounded to mono8) divided
    by 255: a full-size logged frame and the 32x32 view published on ``image`` give the same input.
    """
    image = np.asarray(frame.image)
    if image.dtype != np.uint8 or image.size == 0:
        raise ValueError(f"camera frames must be non-empty uint8, got {image.dtype} {image.shape}")
    return policy_view(image, int(config["observation"]["image_size"])).astype(np.float64) / 255.0
