"""Where a policy was shown wrong: its doubt, learnt from the person's labels.

A GP's variance says how far a view is from those it was taught. It cannot say that a view it was
taught at now calls for another action, and that is where the policies here are wrong
(docs/results/calibration.md: at 85-99 % of their wrong ticks the nearest taught label was wrong
there too). Every label the person gives is also a test of every policy at that view. ``Doubt``
regresses its outcome, 1 where the policy's action was more than ``learning.agree_tol`` from the
person's and 0 where it was not, with a GP of prior mean 0. A policy is then unsure where it was
shown wrong as well as where it was never taught. Only views the policy knew (s below theta) are
judged: elsewhere its variance already says it does not know.
"""

from __future__ import annotations

import numpy as np

from lira_hw.learning.gp import Hyperparameters, OnlineGP

# A 0/1 outcome varies by at most 0.25: signal and noise variance alike, so one wrong label at a view
# gives a doubt of 0.5 there, five in a row 0.83, and one right label after one wrong 0.33.
OUTCOME_VARIANCE = 0.25
# Outcomes kept per policy; beyond, each is an Eq. 3 correction. A doubt is a coarse map, and three of
# them at 2000 outcomes would cost a tick more than the novice's own 2000 points (`bench learn`).
MAX_OUTCOMES = 500


class Doubt:
    """The chance that a policy's action is wrong at a view, as far as the person's labels showed it."""

    def __init__(
        self, lengthscales: np.ndarray, X: np.ndarray | None = None, Y: np.ndarray | None = None
    ) -> None:
        hyper = Hyperparameters(lengthscales, OUTCOME_VARIANCE, OUTCOME_VARIANCE)
        self.gp = OnlineGP(hyper, 1, MAX_OUTCOMES, X, Y)

    @property
    def lengthscales(self) -> np.ndarray:
        """How far one outcome carries in each input dimension."""
        return self.gp.hyper.lengthscales

    @property
    def n(self) -> int:
        """Number of outcomes stored."""
        return self.gp.n

    def at(self, x: np.ndarray) -> float:
        """The doubt in [0, 1] at input ``x``: 0 where no outcome was seen."""
        if not self.gp.n:
            return 0.0
        return float(np.clip(self.gp.predict(x).mean[0, 0], 0.0, 1.0))

    def learn(self, x: np.ndarray, wrong: bool, theta: float) -> str:
        """Take one outcome at ``x`` by the GP's own rule (``OnlineGP.learn``: add where unsure, else
        paper Eq. 3, so a view judged again and again does not fill the data)."""
        return self.gp.learn(x, np.array([1.0 if wrong else 0.0]), theta)

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the outcomes, as saved (``X_doubt``, ``Y_doubt``)."""
        data = self.gp.arrays()
        return {"X_doubt": data["X"], "Y_doubt": data["Y"]}

    def like(self, arrays: dict[str, np.ndarray]) -> Doubt:
        """A doubt of these lengthscales holding ``arrays`` (as ``arrays()`` gives)."""
        return Doubt(self.lengthscales, arrays["X_doubt"], arrays["Y_doubt"])
