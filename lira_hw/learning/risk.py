"""The risk: where the person soon stepped in unasked (ThriftyDAgger's idea, Hoque et al. 2021: ask
before the person must take over).

The paper asks where the novice is unsure. The person also steps in unasked, where a confident
policy drives wrong (docs/results/calibration.md: most unasked takeovers come over a confident
novice), and there its variance cannot warn. ``Risk`` keeps the inputs of the ticks the watched
policies drove within the last ``learning.risk_horizon`` seconds. When the person takes over unasked,
each of them is an outcome 1 in the doubt of the policy that drove; each that leaves the window with
no takeover is an outcome 0. A policy is then unsure, and LIRA asks or turns elsewhere, where it was
taken over from soon after. ``learning.risk_policies`` says whose: the novice's alone, or also each
expert's, for the ticks LIRA followed it (and both experts' for their average).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lira_hw.learning.doubt import Doubt
from lira_hw.learning.policy import GPPolicy, spread_lengthscales

EXPERT = "expert:"  # a decision's source when LIRA followed one expert: "expert:<name>"


class Risk:
    """Teaches the watched policies' doubts from unasked takeovers; give it every tick (``tick``)."""

    def __init__(self, watched: Mapping[str, GPPolicy], ticks: int, theta: float) -> None:
        """``watched``: the policies by name ("novice" and experts' names), each with a doubt."""
        self.watched, self.theta = dict(watched), theta
        self._window: deque[list[tuple[GPPolicy, np.ndarray]]] = deque(maxlen=ticks)
        self._was_active = self._was_queried = False
        self.takeovers = 0

    @property
    def window(self) -> int:
        """Ticks within the horizon: how many a takeover teaches at most."""
        return self._window.maxlen or 0

    @classmethod
    def from_config(
        cls, novice: GPPolicy, experts: Sequence[GPPolicy], config: Mapping[str, Any]
    ) -> Risk | None:
        """The risk over ``learning.risk_horizon`` seconds of ``teach.rate`` ticks, of the novice or
        of every policy (``learning.risk_policies``), each takeover carrying
        ``learning.risk_lengthscale_cap`` spreads of each latent (0: as far as the policy's own
        lengthscales); None at a horizon of 0. A watched policy without a doubt is given one."""
        learning = config["learning"]
        ticks = round(float(learning["risk_horizon"]) * float(config["teach"]["rate"]))
        if ticks <= 0:
            return None
        cap = float(learning["risk_lengthscale_cap"])
        watched = {"novice": (novice, experts)}
        if learning["risk_policies"] == "all":
            watched |= {expert.name: (expert, [expert]) for expert in experts}
        for policy, latents_of in watched.values():
            if policy.doubt is None:
                reach = spread_lengthscales(latents_of, cap) if cap > 0 else policy.gp.hyper.lengthscales
                policy.doubt = Doubt(reach)
        return cls({name: policy for name, (policy, _) in watched.items()}, ticks, float(learning["theta"]))

    def drivers(self, source: str) -> list[GPPolicy]:
        """The watched policies whose action a decision of ``source`` executed."""
        if source == "average":
            return [p for name, p in self.watched.items() if name != "novice"]
        name = source.removeprefix(EXPERT)
        return [self.watched[name]] if name in self.watched else []

    def tick(
        self, source: str, latents: Mapping[str, np.ndarray] | None, human_active: bool, queried: bool
    ) -> None:
        """One decision: who drove (its ``source``), the latents of its views (needed only where a
        watched policy drove), whether the person is in control, and whether the robot asks."""
        if human_active and not self._was_active and not self._was_queried:
            self.takeovers += 1
            while self._window:
                for policy, x in self._window.popleft():
                    policy.doubt.learn(x, True, self.theta)
        elif latents is not None and (drivers := self.drivers(source)):
            if len(self._window) == self._window.maxlen:
                for policy, x in self._window.popleft():
                    policy.doubt.learn(x, False, self.theta)
            self._window.append([(policy, policy.features(latents)) for policy in drivers])
        self._was_active, self._was_queried = human_active, queried
