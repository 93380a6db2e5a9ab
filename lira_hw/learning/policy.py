"""GP policies: sensor encoders feeding one online GP over (linear, angular) velocity.

An expert sees one sensor and is cloned from demonstrations; the novice sees the concatenated latents
of every expert's sensor, starts empty with the experts' hyperparameters and learns online with the
paper's update rule. Actions are stored in units of the velocity limits, so both outputs share one
kernel (and one Cholesky factor) and the normalised variance is a single number per policy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from lira_hw.learning.doubt import Doubt
from lira_hw.learning.gp import Hyperparameters, OnlineGP, fit_hyperparameters
from lira_hw.learning.two_scale_gp import TwoScaleGP

ACTIONS = ("linear", "angular")


class ViewEncoder(Protocol):
    """What a policy needs of an encoder (``lira_hw.learning.encoders.Encoder`` is one)."""

    sensor: str
    latent: int

    def encode(self, views: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Prediction:
    """A policy's action [m/s, rad/s] and normalised variance s in [0, 1] (0: next to its data)."""

    action: np.ndarray
    variance: float

    @property
    def linear(self) -> float:
        """Linear velocity [m/s]."""
        return float(self.action[0])

    @property
    def angular(self) -> float:
        """Angular velocity [rad/s]."""
        return float(self.action[1])

    def confident(self, theta: float) -> bool:
        """True where the policy may act on its own: s < theta."""
        return self.variance < theta


def encode_views(encoders: Mapping[str, ViewEncoder], obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Latent code of each sensor's view, each encoder run once (share the result between policies)."""
    missing = [sensor for sensor in encoders if sensor not in obs]
    if missing:
        raise KeyError(f"observation lacks {', '.join(missing)} (has {', '.join(obs) or 'nothing'})")
    return {sensor: enc.encode(np.asarray(obs[sensor])[None])[0] for sensor, enc in encoders.items()}


class GPPolicy:
    """Encoders of its sensors + one ``OnlineGP`` on their concatenated latents, two outputs; and,
    when it has one, its ``Doubt``: where the person's labels showed it wrong."""

    def __init__(
        self,
        name: str,
        encoders: Mapping[str, ViewEncoder],
        gp: OnlineGP | TwoScaleGP,
        action_scale: Sequence[float],
        doubt: Doubt | None = None,
    ) -> None:
        if sum(enc.latent for enc in encoders.values()) != gp.dim or gp.n_outputs != len(ACTIONS):
            raise ValueError(f"policy {name}: GP of dim {gp.dim} does not fit its encoders' latents")
        if doubt is not None and doubt.lengthscales.size != gp.dim:
            raise ValueError(f"policy {name}: doubt of dim {doubt.lengthscales.size}, its GP's {gp.dim}")
        self.name = name
        self.encoders = dict(encoders)
        self.gp = gp
        self.action_scale = np.asarray(action_scale, dtype=np.float64)
        self.doubt = doubt

    @property
    def sensors(self) -> tuple[str, ...]:
        """The sensors this policy reads, in the order of its input."""
        return tuple(self.encoders)

    @property
    def size(self) -> int:
        """Number of points in its data."""
        return self.gp.n

    def features(self, latents: Mapping[str, np.ndarray]) -> np.ndarray:
        """The GP input: the latents of this policy's sensors, concatenated."""
        return np.concatenate([latents[sensor] for sensor in self.encoders])

    def predict(self, obs: Mapping[str, np.ndarray]) -> Prediction:
        """Action and normalised variance for one observation (views by sensor)."""
        return self.predict_latents(encode_views(self.encoders, obs))

    def predict_latents(self, latents: Mapping[str, np.ndarray]) -> Prediction:
        """As ``predict``, from latents already computed this tick. With a doubt, s is the larger of
        the GP's normalised variance and the doubt there."""
        x = self.features(latents)
        post = self.gp.predict(x)
        s = float(post.s[0])
        if self.doubt is not None:
            s = max(s, self.doubt.at(x))
        return Prediction(post.mean[0] * self.action_scale, s)

    def judge_latents(
        self, latents: Mapping[str, np.ndarray], action: Sequence[float], theta: float, agree_tol: float
    ) -> bool | None:
        """Teach its doubt whether its action at these latents was more than ``agree_tol`` (in units of
        the limits) from the person's ``action``, where it knew the view (the GP's s below ``theta``).
        Returns whether it was wrong; None where it did not know the view, or has no doubt."""
        if self.doubt is None:
            return None
        x = self.features(latents)
        post = self.gp.predict(x)  # the prediction of this tick, cached
        if post.s[0] >= theta:
            return None
        wrong = bool(np.max(np.abs(post.mean[0] - np.asarray(action) / self.action_scale)) > agree_tol)
        self.doubt.learn(x, wrong, theta)
        return wrong

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of what it learnt, as saved: its GP's data and its doubt's outcomes."""
        return {**self.gp.arrays(), **(self.doubt.arrays() if self.doubt is not None else {})}

    def like(self, arrays: dict[str, np.ndarray], hyper: Hyperparameters | None = None) -> GPPolicy:
        """This policy holding ``arrays`` (as ``arrays()`` gives), with ``hyper`` or its GP's own."""
        doubt = None if self.doubt is None else self.doubt.like(arrays)
        return GPPolicy(self.name, self.encoders, self.gp.like(arrays, hyper), self.action_scale, doubt)

    def update(self, obs: Mapping[str, np.ndarray], action: Sequence[float], theta: float) -> str:
        """Learn label ``action`` at ``obs``; returns what it did (see ``update_latents``)."""
        return self.update_latents(encode_views(self.encoders, obs), action, theta)

    def update_latents(self, latents: Mapping[str, np.ndarray], action: Sequence[float], theta: float) -> str:
        """Learn label ``action`` at these latents by the GP's rule (``OnlineGP.learn``: add where
        unsure, else paper Eq. 3); returns "added", "corrected" or "corrected (data full)"."""
        y = np.asarray(action, dtype=np.float64) / self.action_scale
        return self.gp.learn(self.features(latents), y, theta)


def action_scale(config: Mapping[str, Any]) -> np.ndarray:
    """The velocity limits [m/s, rad/s] that actions are stored in units of."""
    return np.array([config["base"]["max_linear"], config["base"]["max_angular"]], dtype=np.float64)


def train_expert(
    sensor: str,
    views: np.ndarray,
    actions: np.ndarray,
    config: Mapping[str, Any],
    unlabelled: np.ndarray | None = None,
) -> GPPolicy:
    """Behavioural cloning: an autoencoder on the views, then a GP from latents to actions [m/s, rad/s].

    The latent size is ``learning.<sensor>_latent``; with more than ``learning.max_points``
    demonstrations a seeded random subset is kept in the GP (all of them train the encoder). The
    ``unlabelled`` views (seen while demonstrating, with no label: the camera's with no line in view)
    train the encoder too, so that they get latents of their own instead of sharing a taught view's;
    the GP holds only labelled views, so it is unsure there. With ``learning.expert_lengthscale_cap``
    each fitted lengthscale is capped at that many spreads of its latent in the taught data, so that
    a latent the action does not depend on still counts for the confidence, but the action's
    generalisation is capped too; with ``learning.expert_confidence_cap`` only the confidence is (a
    ``TwoScaleGP`` holding every taught view at both scales), and the action keeps the fitted ones.
    """
    from lira_hw.learning.encoders import train_encoder  # torch only where encoders are trained

    learning = config["learning"]
    views = np.asarray(views, dtype=np.float64)
    actions = np.asarray(actions, dtype=np.float64)
    if len(views) != len(actions) or actions.shape[1:] != (len(ACTIONS),):
        raise ValueError(f"need N views and N x 2 actions, got {views.shape} and {actions.shape}")
    seed = int(learning["seed"])
    seen = views if unlabelled is None or not len(unlabelled) else np.concatenate([views, unlabelled])
    latent, squash = int(learning[f"{sensor}_latent"]), bool(learning["latent_squash"])
    epochs = int(learning["encoder_epochs"])
    encoder = train_encoder(sensor, seen, latent, seed=seed, squash=squash, epochs=epochs)
    X = encoder.encode(views)
    Y = actions / action_scale(config)
    hyper = capped(fit_hyperparameters(X, Y, seed=seed), X, float(learning["expert_lengthscale_cap"]))
    cap, conf_cap = int(learning["max_points"]), float(learning["expert_confidence_cap"])
    if len(X) > cap:
        rows = np.sort(np.random.default_rng(seed).choice(len(X), cap, replace=False))
        X, Y = X[rows], Y[rows]
    gp: OnlineGP | TwoScaleGP = OnlineGP(hyper, len(ACTIONS), cap, X, Y)
    if conf_cap > 0:
        gp = TwoScaleGP(hyper, capped(hyper, X, conf_cap), len(ACTIONS), cap, X, Y)
    return GPPolicy(sensor, {sensor: encoder}, gp, action_scale(config))


def make_novice(experts: Sequence[GPPolicy], config: Mapping[str, Any]) -> GPPolicy:
    """An empty policy on all the experts' latents, with hyperparameters from theirs.

    With ``learning.novice_lengthscales = "spread"`` (the default) each lengthscale is
    ``learning.novice_lengthscale_cap`` spreads of its latent in its expert's data; with "experts" it
    is the experts' fitted one capped there (the paper re-uses the experts' hyperparameters). Experts
    taught without conflicting labels fit lengthscales of about one spread, which tell their own
    world apart; a novice with them took 5 teaching laps or more on seed 0 of the 120 m course and
    mostly did not learn it in 8 (docs/results/calibration.md). The route-taught experts fitted
    medians of 6-8 latent units, so the cap made nearly all of theirs 3 spreads. The novice must
    notice a new situation in any latent (an obstacle the camera expert never saw, a bend after a
    straight), so no latent is left nearly flat. With
    ``learning.novice_confidence_cap`` > 0 the confidence is the variance of a second GP whose
    lengthscales are capped at that many spreads (a ``TwoScaleGP``). The signal and noise variances
    are the experts' means (in units of the limits); ``learning.novice_noise`` > 0 sets the noise to
    that share of the signal instead (measured, and worse: docs/results/calibration.md).
    """
    if not experts:
        raise ValueError("the novice needs at least one expert")
    encoders: dict[str, ViewEncoder] = {}
    for expert in experts:
        encoders.update(expert.encoders)
    learning = config["learning"]
    hyper = _capped_hyperparameters(
        experts, float(learning["novice_lengthscale_cap"]), learning["novice_lengthscales"] == "spread"
    )
    hyper = _noisier(hyper, float(learning["novice_noise"]))
    cap, conf_cap = int(learning["max_points"]), float(learning["novice_confidence_cap"])
    if conf_cap > 0:
        confidence = _noisier(_capped_hyperparameters(experts, conf_cap), float(learning["novice_noise"]))
        gp: OnlineGP | TwoScaleGP = TwoScaleGP(hyper, confidence, len(ACTIONS), cap)
    else:
        gp = OnlineGP(hyper, len(ACTIONS), cap)
    return GPPolicy("novice", encoders, gp, action_scale(config), new_doubt(experts, config))


def new_doubt(experts: Sequence[GPPolicy], config: Mapping[str, Any]) -> Doubt | None:
    """An empty ``Doubt`` for a policy on these experts' latents (one expert: for that expert), its
    lengthscales theirs capped at ``learning.doubt_lengthscale_cap`` spreads of each latent; None
    when that is 0 (the confidence is the variance alone, as the paper's)."""
    learning = config["learning"]
    cap = float(learning["doubt_lengthscale_cap"])
    if cap <= 0:
        return None
    return Doubt(_capped_hyperparameters(experts, cap).lengthscales)


def give_doubts(experts: Sequence[GPPolicy], novice: GPPolicy, config: Mapping[str, Any]) -> None:
    """With ``learning.doubt_lengthscale_cap`` above 0, give every policy that has none an empty doubt
    (an expert's on its own latents, the novice's on all the experts'); with
    ``learning.doubt_policies = "novice"``, the novice alone."""
    if config["learning"]["doubt_policies"] == "all":
        for expert in experts:
            if expert.doubt is None:
                expert.doubt = new_doubt([expert], config)
    if novice.doubt is None:
        novice.doubt = new_doubt(experts, config)


def teach_doubts(
    policies: Sequence[GPPolicy],
    latents: Mapping[str, np.ndarray],
    action: Sequence[float],
    theta: float,
    agree_tol: float,
) -> None:
    """A label from the person is a test of every policy at that view: each policy's doubt learns
    whether its action was the person's ``action`` (``GPPolicy.judge_latents``); the novice's before
    it learns the label."""
    for policy in policies:
        policy.judge_latents(latents, action, theta, agree_tol)


def spread_lengthscales(experts: Sequence[GPPolicy], cap: float) -> np.ndarray:
    """``cap`` spreads of each latent of the experts' data, concatenated in their order."""
    return np.concatenate([cap * _spread(e.gp.inputs) for e in experts])


def _spread(X: np.ndarray) -> np.ndarray:
    """Each column's standard deviation, at least 1e-3: the unit the lengthscale caps count in."""
    return np.maximum(np.asarray(X).std(axis=0), 1e-3)


def capped(hyper: Hyperparameters, X: np.ndarray, cap: float) -> Hyperparameters:
    """``hyper`` with each lengthscale capped at ``cap`` spreads of its column of ``X`` (0: as it is)."""
    if cap <= 0 or len(X) < 2:
        return hyper
    ls = np.minimum(hyper.lengthscales, cap * _spread(X))
    return Hyperparameters(ls, hyper.signal_variance, hyper.noise_variance)


def _noisier(hyper: Hyperparameters, share: float) -> Hyperparameters:
    """``hyper`` with its noise variance ``share`` of its signal variance (0: as it is)."""
    if share <= 0:
        return hyper
    return Hyperparameters(hyper.lengthscales, hyper.signal_variance, share * hyper.signal_variance)


def _capped_hyperparameters(experts: Sequence[GPPolicy], cap: float, spread: bool = False) -> Hyperparameters:
    """The experts' lengthscales concatenated, each capped at ``cap`` spreads of its latent; with
    ``spread``, each ``cap`` spreads of its latent (``cap`` 0: the experts' own, either way)."""
    lengthscales = (
        spread_lengthscales(experts, cap)
        if spread and cap > 0
        else np.concatenate([capped(e.gp.hyper, e.gp.inputs, cap).lengthscales for e in experts])
    )
    return Hyperparameters(
        lengthscales,
        float(np.mean([e.gp.hyper.signal_variance for e in experts])),
        float(np.mean([e.gp.hyper.noise_variance for e in experts])),
    )
