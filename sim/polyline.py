"""A course's centre line as a polyline: signed distance, progress, closest point and tangent.

Distances are signed like REP 103's y axis: positive when the point lies left of the line seen in the
direction of travel. Progress is the arc length of the closest point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Projection:
    """Where a point projects onto the line: arc length, signed distance, closest point, tangent yaw."""

    progress: float
    distance: float
    x: float
    y: float
    heading: float


class Polyline:
    """An open 2D polyline with cumulative arc length; queries are vectorised over its segments."""

    def __init__(self, points: np.ndarray) -> None:
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"a polyline needs at least two 2D points, got shape {pts.shape}")
        seg = np.diff(pts, axis=0)
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(seg_len <= 0):
            raise ValueError("a polyline must not repeat a point")
        self.points = pts
        self._a = pts[:-1]
        self._seg = seg
        self._seg_len = seg_len
        self._seg_len2 = seg_len**2
        self._heading = np.arctan2(seg[:, 1], seg[:, 0])
        self.s = np.concatenate([[0.0], np.cumsum(seg_len)])

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.s[-1])

    def project(self, x: float, y: float, near: float | None = None, window: float = 3.0) -> Projection:
        """The closest point of the line to (x, y).

        With ``near`` (a previous progress), only segments within ``window`` m of arc length are
        searched, so a course that passes close to itself never makes progress jump; when the point is
        farther than the window from those segments the whole line is searched.
        """
        lo, hi = 0, len(self._seg)
        if near is not None:
            lo = max(int(np.searchsorted(self.s, near - window)) - 1, 0)
            hi = min(int(np.searchsorted(self.s, near + window)) + 1, len(self._seg))
        proj = self._project_range(x, y, lo, hi)
        if near is not None and abs(proj.distance) > window and (lo, hi) != (0, len(self._seg)):
            proj = self._project_range(x, y, 0, len(self._seg))
        return proj

    def _project_range(self, x: float, y: float, lo: int, hi: int) -> Projection:
        a, seg = self._a[lo:hi], self._seg[lo:hi]
        dx, dy = x - a[:, 0], y - a[:, 1]
        t = np.clip((dx * seg[:, 0] + dy * seg[:, 1]) / self._seg_len2[lo:hi], 0.0, 1.0)
        ex, ey = dx - t * seg[:, 0], dy - t * seg[:, 1]
        i = int(np.argmin(ex * ex + ey * ey))
        cross = seg[i, 0] * dy[i] - seg[i, 1] * dx[i]
        dist = math.hypot(ex[i], ey[i])
        k = lo + i
        return Projection(
            progress=float(self.s[k] + t[i] * self._seg_len[k]),
            distance=dist if cross >= 0 else -dist,
            x=float(a[i, 0] + t[i] * seg[i, 0]),
            y=float(a[i, 1] + t[i] * seg[i, 1]),
            heading=float(self._heading[k]),
        )

    def signed_distance(self, x: float, y: float) -> float:
        """Distance to the line [m], positive on its left."""
        return self.project(x, y).distance

    def progress(self, x: float, y: float) -> float:
        """Arc length of the closest point [m]."""
        return self.project(x, y).progress

    def points_at(self, s: np.ndarray | float) -> np.ndarray:
        """Points at arc lengths ``s`` (clipped to the line), shape (..., 2)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        return np.stack(
            [np.interp(s, self.s, self.points[:, 0]), np.interp(s, self.s, self.points[:, 1])], -1
        )

    def heading_at(self, s: np.ndarray | float) -> np.ndarray:
        """Tangent yaw [rad] at arc lengths ``s``."""
        k = np.clip(
            np.searchsorted(self.s, np.asarray(s, dtype=np.float64), side="right") - 1, 0, len(self._seg) - 1
        )
        return self._heading[k]

    def normals(self) -> np.ndarray:
        """Unit left normals at the vertices (averaged over the neighbouring segments), shape (N, 2)."""
        t = self._seg / self._seg_len[:, None]
        tv = np.vstack([t[:1], t[:-1] + t[1:], t[-1:]])
        tv /= np.linalg.norm(tv, axis=1)[:, None]
        return np.stack([-tv[:, 1], tv[:, 0]], axis=1)

    def simplified(self, tolerance: float) -> np.ndarray:
        """Indices of a subset of the points whose chords stay within ``tolerance`` m of the line."""
        keep, i, n = [0], 0, len(self.points)
        while i < n - 1:
            j = i + 1
            while j + 1 < n and self._within(i, j + 1, tolerance):
                j += 1
            keep.append(j)
            i = j
        return np.array(keep)

    def _within(self, i: int, j: int, tolerance: float) -> bool:
        a, b, mid = self.points[i], self.points[j], self.points[i + 1 : j]
        ab = b - a
        cross = ab[0] * (mid[:, 1] - a[1]) - ab[1] * (mid[:, 0] - a[0])
        return bool(np.all(np.abs(cross) <= tolerance * math.hypot(ab[0], ab[1])))
