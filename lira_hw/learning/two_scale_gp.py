"""A GP whose action and confidence are learnt at two lengthscales, each keeping its own points.

The mean wants long lengthscales, so that what was taught at one bend carries to the next; the
confidence wants short ones, so that a view unlike every taught view is unsure (docs/results/
calibration.md: one set of lengthscales could not do both for the novice). ``TwoScaleGP`` keeps an
``OnlineGP`` for the mean and a second one, with shorter lengthscales, whose variance alone is read.
Each adds a taught view only where it is itself unsure, so the mean's data stay as sparse as a
single GP's would (denser data at long lengthscales make its mean ring), while the confidence
remembers every view it was taught at on its own scale.
"""

from __future__ import annotations

import numpy as np

from lira_hw.learning.gp import GPPrediction, Hyperparameters, OnlineGP


class TwoScaleGP:
    """``OnlineGP``'s interface; ``predict`` gives the mean GP's mean and the confidence GP's variance."""

    def __init__(
        self,
        hyper: Hyperparameters,
        confidence: Hyperparameters,
        n_outputs: int,
        max_points: int,
        X: np.ndarray | None = None,
        Y: np.ndarray | None = None,
        X_confidence: np.ndarray | None = None,
    ) -> None:
        if confidence.dim != hyper.dim:
            raise ValueError(f"confidence lengthscales of dim {confidence.dim}, the mean's {hyper.dim}")
        self.mean_gp = OnlineGP(hyper, n_outputs, max_points, X, Y)
        seen = X if X_confidence is None else X_confidence
        self.confidence_gp = OnlineGP(
            confidence, 1, max_points, seen, None if seen is None else np.zeros(len(seen))
        )

    @property
    def hyper(self) -> Hyperparameters:
        """The mean's hyperparameters."""
        return self.mean_gp.hyper

    @property
    def confidence(self) -> Hyperparameters:
        """The hyperparameters whose variance is the confidence."""
        return self.confidence_gp.hyper

    n = property(lambda self: self.mean_gp.n, doc="Number of points of the mean.")
    full = property(lambda self: self.mean_gp.full, doc="True when the mean's data are full.")
    dim = property(lambda self: self.mean_gp.dim, doc="Input dimension.")
    n_outputs = property(lambda self: self.mean_gp.n_outputs, doc="Number of outputs.")
    max_points = property(lambda self: self.mean_gp.max_points, doc="Cap on each GP's points.")
    inputs = property(lambda self: self.mean_gp.inputs, doc="The mean's inputs (n x D), read-only.")
    targets = property(lambda self: self.mean_gp.targets, doc="The mean's targets (n x P), read-only.")

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the data, as saved: the mean's X and Y, the confidence's inputs."""
        return {**self.mean_gp.arrays(), "X_confidence": np.array(self.confidence_gp.inputs)}

    def like(self, arrays: dict[str, np.ndarray], hyper: Hyperparameters | None = None) -> TwoScaleGP:
        """A GP of this kind and cap holding ``arrays``, with ``hyper`` or this mean's hyperparameters.

        The confidence's hyperparameters are kept: they are the novice's notion of a new view.
        """
        return TwoScaleGP(
            hyper or self.hyper,
            self.confidence,
            self.n_outputs,
            self.max_points,
            arrays["X"],
            arrays["Y"],
            arrays["X_confidence"],
        )

    def reset(self, X: np.ndarray, Y: np.ndarray) -> None:
        """Replace the data by (X, Y) in both GPs."""
        self.mean_gp.reset(X, Y)
        self.confidence_gp.reset(X, np.zeros(len(self.mean_gp.inputs)))

    def predict(self, x: np.ndarray) -> GPPrediction:
        """The mean GP's mean; the confidence GP's variances and s."""
        mean = self.mean_gp.predict(x)
        conf = self.confidence_gp.predict(x)
        return GPPrediction(mean.mean, conf.var_f, conf.var_y, conf.s)

    def learn(self, x: np.ndarray, y: np.ndarray, theta: float) -> str:
        """``OnlineGP.learn`` on the mean; the confidence adds x where it was unsure there."""
        if not (self.confidence_gp.full or self.confidence_gp.predict(x).s[0] < theta):
            self.confidence_gp.add(x, np.zeros(1))
        return self.mean_gp.learn(x, y, theta)

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        """Append (x, y) to both GPs."""
        self.mean_gp.add(x, y)
        self.confidence_gp.add(x, np.zeros(1))

    def correct(self, x: np.ndarray, a: np.ndarray) -> None:
        """Paper Eq. 3 on the mean GP's targets; the confidence does not depend on targets."""
        self.mean_gp.correct(x, a)
