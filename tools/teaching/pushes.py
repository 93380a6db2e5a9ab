"""Pushes off the path: now and then a seeded random command for a short seeded time, so that a lap
also shows the states a policy gets into off its path, and how it recovers from them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lira_hw.interfaces import Twist

PUSH_SALT = 24  # keeps a layout's pushes apart from its world's own draws of the same seed


@dataclass(frozen=True)
class Pushes:
    """The user's pushes off the path in a lap: the k-th (k >= 1) starts at ``k * every`` s of sim time
    and lasts a random time in [``shortest``, ``longest``] s; each drawn from ``seed`` and k alone, so
    the same seed gives the same pushes however the lap went."""

    seed: int
    every: float = 8.0
    shortest: float = 0.6
    longest: float = 1.6

    def command(self, stamp: float, limits: np.ndarray) -> Twist | None:
        """The push's command at sim time ``stamp`` (within the base's ``limits``), None between pushes."""
        k = int(stamp // self.every)
        if k < 1:
            return None
        rng = np.random.default_rng([self.seed, PUSH_SALT, k])
        duration = rng.uniform(self.shortest, self.longest)
        linear, rate, side = rng.uniform(0.0, limits[0]), rng.uniform(0.0, limits[1]), rng.choice((-1.0, 1.0))
        return Twist(float(linear), float(side * rate)) if stamp - k * self.every < duration else None
