"""The novice's risk: where the person soon stepped in unasked (ThriftyDAgger's idea, Hoque et al.
2021: ask before the person must take over).

The paper asks where the novice is unsure. The person also steps in unasked, where a confident
novice drives wrong (docs/results/calibration.md: most unasked takeovers come over a confident
novice), and there its variance cannot warn. ``Risk`` keeps the novice's inputs of the ticks it drove
within the last ``learning.risk_horizon`` seconds. When the person takes over unasked, each of them
is an outcome 1 in the novice's doubt; each that leaves the window with no takeover is an outcome 0.
The novice is then unsure, and asks, where it was taken over from soon after.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lira_hw.learning.doubt import Doubt
from lira_hw.learning.policy import GPPolicy, spread_lengthscales


class Risk:
    """Teaches the novice's doubt from unasked takeovers; give it every tick's outcome (``tick``)."""

    def __init__(self, novice: GPPolicy, ticks: int, theta: float, lengthscales: np.ndarray) -> None:
        if novice.doubt is None:  # the risk alone
            novice.doubt = Doubt(lengthscales)
        self.novice, self.theta = novice, theta
        self._window: deque[np.ndarray] = deque(maxlen=ticks)
        self._was_active = self._was_queried = False
        self.takeovers = 0

    @classmethod
    def from_config(
        cls, novice: GPPolicy, experts: Sequence[GPPolicy], config: Mapping[str, Any]
    ) -> Risk | None:
        """The novice's risk over ``learning.risk_horizon`` seconds of ``teach.rate`` ticks, carrying
        ``learning.risk_lengthscale_cap`` spreads of each latent (0: as far as the novice's labels do);
        None at a horizon of 0."""
        learning = config["learning"]
        ticks = round(float(learning["risk_horizon"]) * float(config["teach"]["rate"]))
        if ticks <= 0:
            return None
        cap = float(learning["risk_lengthscale_cap"])
        reach = spread_lengthscales(experts, cap) if cap > 0 else novice.gp.hyper.lengthscales
        return cls(novice, ticks, float(learning["theta"]), reach)

    def tick(self, x: np.ndarray | None, human_active: bool, queried: bool) -> None:
        """One decision: the novice's input ``x`` where it drove (else None), whether the person is in
        control, and whether the robot asks."""
        if human_active and not self._was_active and not self._was_queried:
            self.takeovers += 1
            while self._window:
                self.novice.doubt.learn(self._window.popleft(), True, self.theta)
        elif x is not None:
            if len(self._window) == self._window.maxlen:
                self.novice.doubt.learn(self._window.popleft(), False, self.theta)
            self._window.append(x)
        self._was_active, self._was_queried = human_active, queried
