"""Samples to revolutions: one ``Scan`` per turn, binned into evenly spaced angles (a miss is inf)."""

from __future__ import annotations

import math

import numpy as np

from drivers.rplidar.protocol import Samples
from lira_hw.interfaces import Clock, Scan, wall_clock


class ScanAssembler:
    """Cuts the sample stream at start-of-revolution flags and bins each turn into ``beams`` angles.

    Device angles are clockwise degrees; a Scan's are counter-clockwise radians from straight ahead
    (REP 103), ``angle_min = -pi``. The first partial turn is dropped (as the SDK does), so is a turn
    with fewer than ``min_samples`` samples (a spurious flag after garbage). Several samples in one
    bin keep the nearest.
    """

    def __init__(
        self,
        beams: int = 360,
        *,
        range_min: float = 0.15,
        range_max: float = 12.0,
        mount_yaw: float = 0.0,
        min_samples: int = 16,
        clock: Clock = wall_clock,
    ) -> None:
        self.beams = beams
        self.range_min = range_min
        self.range_max = range_max
        self.mount_yaw = mount_yaw
        self.min_samples = min_samples
        self.clock = clock
        self.increment = 2 * math.pi / beams
        self.short_revolutions = 0
        self._parts: list[Samples] = []
        self._started = False
        self._last_stamp: float | None = None

    def reset(self) -> None:
        """Forget the turn in progress (after a restart of the stream)."""
        self._parts, self._started, self._last_stamp = [], False, None

    def add(self, samples: Samples) -> list[Scan]:
        """The scans that ``samples`` complete."""
        scans: list[Scan] = []
        prev = 0
        for i in np.flatnonzero(samples.start):
            self._take(samples, prev, i)
            scan = self._finish()
            if scan is not None:
                scans.append(scan)
            self._started, self._parts, prev = True, [], int(i)
        self._take(samples, prev, len(samples))
        return scans

    def _take(self, s: Samples, a: int, b: int) -> None:
        if b > a:
            self._parts.append(Samples(s.angle[a:b], s.distance[a:b], s.quality[a:b], s.start[a:b]))

    def _finish(self) -> Scan | None:
        if not self._started:
            return None
        n = sum(len(p) for p in self._parts)
        if n < self.min_samples:
            self.short_revolutions += 1
            return None
        angle = np.concatenate([p.angle for p in self._parts])
        dist = np.concatenate([p.distance for p in self._parts])
        quality = np.concatenate([p.quality for p in self._parts])
        phi = self.mount_yaw - np.radians(angle)
        idx = np.rint((phi + math.pi) / self.increment).astype(np.int64) % self.beams
        r = dist / 1000.0
        valid = (dist > 0) & (r <= self.range_max)
        ranges = np.full(self.beams, np.inf, np.float32)
        np.minimum.at(ranges, idx[valid], r[valid].astype(np.float32))
        intensities = np.zeros(self.beams, np.float32)
        np.maximum.at(intensities, idx[valid], quality[valid].astype(np.float32))
        stamp = self.clock()
        scan_time = stamp - self._last_stamp if self._last_stamp is not None else 0.0
        self._last_stamp = stamp
        return Scan(
            stamp, -math.pi, self.increment, ranges, intensities, self.range_min, self.range_max, scan_time
        )
