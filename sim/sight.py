"""What the floor camera sees of the painted line, from ground truth: the points of the line inside the
camera's view frustum, in the body's frame.

The camera is placed as the simulator places it (``sim.physics.CameraSpec``: ``forward`` ahead of the
body's centre, ``height`` up, pitched ``pitch`` down, a square field of ``fov_deg``, depth between the
renderer's clipping planes), so a point counts exactly where the rendered image would show it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sim.world import WorldSpec

NEAR, FAR = 0.02, 3.0  # [m] the camera renderer's clipping planes (sim.physics)


def _inside(points: np.ndarray, pose: tuple[float, float, float], camera: Any) -> np.ndarray:
    """A mask of the floor ``points`` (world x, y) inside the camera's view frustum at ``pose``."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    eye = np.array([x + camera.forward * c, y + camera.forward * s, camera.height])
    inside = np.zeros(len(points), dtype=bool)
    near = np.hypot(points[:, 0] - eye[0], points[:, 1] - eye[1]) < FAR
    if not near.any():
        return inside
    d = np.column_stack([points[near] - eye[:2], np.full(int(near.sum()), -camera.height)])
    cp, sp = math.cos(camera.pitch), math.sin(camera.pitch)
    axis = np.array([cp * c, cp * s, -sp])
    right = np.array([s, -c, 0.0])
    up = np.cross(right, axis)
    depth, across, above = d @ axis, d @ right, d @ up
    half = math.tan(math.radians(camera.fov_deg) / 2)
    inside[near] = (
        (depth > NEAR) & (depth < FAR) & (np.abs(across) < half * depth) & (np.abs(above) < half * depth)
    )
    return inside


def line_in_view(spec: WorldSpec, pose: tuple[float, float, float], camera: Any) -> bool:
    """True when a point of the painted line (its middle or an edge) is in the floor camera's view."""
    if not spec.painted:
        return False
    centre, normals = spec.line.points, spec.line.normals()
    edges = np.concatenate([centre + k * spec.line_width / 2 * normals for k in (-1, 0, 1)])
    return bool(_inside(edges, pose, camera).any())


def visible_line(spec: WorldSpec, pose: tuple[float, float, float], camera: Any) -> np.ndarray:
    """The centre line's points in view as one run along the line, in the body frame (x ahead, y left)
    [m], ordered away from the body: the run through the visible point nearest the body, walked the way
    that leads ahead. Empty when no centre point is in view or the line is not painted."""
    if not spec.painted:
        return np.empty((0, 2))
    points = spec.line.points
    inside = _inside(points, pose, camera)
    if not inside.any():
        return np.empty((0, 2))
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    rel = points - (x, y)
    body = np.column_stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]])
    seen = np.flatnonzero(inside)
    start = int(seen[np.argmin(np.hypot(body[seen, 0], body[seen, 1]))])
    runs = []
    for step in (1, -1):
        i, run = start, []
        while 0 <= i < len(points) and inside[i]:
            run.append(i)
            i += step
        runs.append(run)
    ahead = max(runs, key=lambda run: body[run[-1], 0] - body[run[0], 0])  # the way that leads forward
    return body[ahead]
