"""Pushes off the path: now and then a seeded random command for a short seeded time, so that a lap
also shows the states a policy gets into off its path, and how it recovers from them; and, among
obstacles, approaches: the robot holds its course straight on at what lies ahead, as a policy that
cannot see it would (the novice following the line into an obstacle), until a seeded distance."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from lira_hw.interfaces import Twist

PUSH_SALT = 24  # keeps a layout's pushes apart from its world's own draws of the same seed


@dataclass
class Pushes:
    """The user's pushes off the path in a lap: the k-th (k >= 1) starts at ``k * every`` s of sim time
    and lasts a random time in [``shortest``, ``longest``] s; each drawn from ``seed`` and k alone, so
    the same seed gives the same pushes however the lap went.

    With ``approaches`` the pushes take turns with approaches: for ``approach_time`` s the robot drives
    straight on at a seeded speed while the nearest obstacle ahead (``ahead``, from the demonstrator)
    is farther than a seeded distance in [``nearest``, ``farthest``] m; from then on the demonstrator
    drives. The pushes are the same for a seed however the lap went; where an approach ends is not.
    """

    seed: int
    every: float = 8.0
    shortest: float = 0.6
    longest: float = 1.6
    approaches: bool = False
    approach_time: float = 6.0
    nearest: float = 0.3
    farthest: float = 1.0
    _ended: set[int] = field(default_factory=set, repr=False)  # the approaches that reached their distance

    def command(self, stamp: float, limits: np.ndarray, ahead: float = math.inf) -> Twist | None:
        """The push's command at sim time ``stamp`` (within the base's ``limits``), None between pushes;
        ``ahead`` is how far ahead the nearest obstacle in the robot's way is [m] (inf: none)."""
        k = int(stamp // self.every)
        if k < 1:
            return None
        rng = np.random.default_rng([self.seed, PUSH_SALT, k])
        duration = rng.uniform(self.shortest, self.longest)
        linear, rate, side = rng.uniform(0.0, limits[0]), rng.uniform(0.0, limits[1]), rng.choice((-1.0, 1.0))
        since = stamp - k * self.every
        if self.approaches and k % 2 == 1:
            speed, stop = rng.uniform(0.5, 1.0) * limits[0], rng.uniform(self.nearest, self.farthest)
            if ahead <= stop:
                self._ended.add(k)
            return Twist(float(speed), 0.0) if since < self.approach_time and k not in self._ended else None
        return Twist(float(linear), float(side * rate)) if since < duration else None
