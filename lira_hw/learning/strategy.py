"""The per-tick decision: who drives, whether to ask the human, and which label the novice learns.

``Lira`` is the paper's Algorithm 1 with ResolveAmbiguity and long-term disambiguation; ``NoExpert``
(novice only, asks the human when unsure, like HG-DAgger) and ``Averaging`` (always the experts'
mean when the novice is unsure) are the paper's baselines. A strategy applies the label to the
novice itself, so replaying the same inputs from the same policies gives the same decisions.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from lira_hw.interfaces import GamepadState
from lira_hw.learning.policy import GPPolicy, Prediction, encode_views, give_doubts, teach_doubts
from lira_hw.learning.risk import Risk


@dataclass(frozen=True)
class HumanInput:
    """The person this tick: in control (deadman held, stick moved) with an action [m/s, rad/s]."""

    active: bool = False
    linear: float = 0.0
    angular: float = 0.0
    long_term: bool = False

    @classmethod
    def from_gamepad(cls, state: GamepadState, config: Mapping[str, Any]) -> HumanInput:
        """Stick deflections scaled by the base's velocity limits; green counts while connected."""
        base = config["base"]
        return cls(
            active=state.active,
            linear=state.linear * float(base["max_linear"]),
            angular=state.angular * float(base["max_angular"]),
            long_term=state.connected and state.long_term,
        )


@dataclass(frozen=True)
class Decision:
    """One tick's record; the fields are those of ``lira_msgs/msg/Decision`` (without the stamp)."""

    strategy: str
    source: str
    linear: float
    angular: float
    queried: bool
    label: tuple[float, float] | None
    label_source: str
    policy_names: tuple[str, ...]
    policy_linear: tuple[float, ...]
    policy_angular: tuple[float, ...]
    policy_variance: tuple[float, ...]
    theta: float
    long_term_expert: str
    novice_size: int
    reason: str

    @property
    def labelled(self) -> bool:
        """True when the novice learnt a label this tick."""
        return self.label is not None

    def to_msg_fields(self) -> dict[str, Any]:
        """Keyword arguments for ``msgs.decision_msg(stamp, **fields)``."""
        label = self.label or (0.0, 0.0)
        return {
            "strategy": self.strategy,
            "source": self.source,
            "linear": self.linear,
            "angular": self.angular,
            "queried": self.queried,
            "labelled": self.labelled,
            "label_source": self.label_source,
            "label_linear": label[0],
            "label_angular": label[1],
            "policy_names": list(self.policy_names),
            "policy_linear": list(self.policy_linear),
            "policy_angular": list(self.policy_angular),
            "policy_variance": list(self.policy_variance),
            "theta": self.theta,
            "long_term_expert": self.long_term_expert,
            "novice_size": self.novice_size,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class _Choice:
    """What a branch decided: the action executed, who it came from, the label for the novice."""

    action: np.ndarray
    source: str
    reason: str
    queried: bool = False
    label_source: str = ""
    label: np.ndarray | None = field(default=None)


class Strategy(ABC):
    """Decide one tick from the observation and the human's input; teach the novice.

    With ``learning.doubt_lengthscale_cap`` above 0, every policy without a doubt is given an empty
    one here, and each human label teaches each policy's doubt (``GPPolicy.judge_latents``). With
    ``learning.risk_horizon`` above 0, unasked takeovers teach the doubt of the novice, or of every
    policy that drove (``lira_hw.learning.risk``).
    """

    name: ClassVar[str]
    person_watches: ClassVar[bool] = True  # a person watches and may step in: the risk learns from its ticks

    def __init__(self, experts: Sequence[GPPolicy], novice: GPPolicy, config: Mapping[str, Any]) -> None:
        learning = config["learning"]
        self.experts = {expert.name: expert for expert in experts}
        self.novice = novice
        self.theta = float(learning["theta"])
        self.slowdown = float(learning["slowdown"])
        self.agree_tol = float(learning["agree_tol"])
        self.dominance = float(learning["dominance"])
        self.scale = novice.action_scale
        self.encoders = dict(novice.encoders)
        for expert in experts:
            self.encoders.update(expert.encoders)
        self.long_term_expert: str | None = None
        self.doubts = float(learning["doubt_lengthscale_cap"]) > 0
        give_doubts(experts, novice, config)
        self.risk = Risk.from_config(novice, experts, config) if self.person_watches else None

    def decide(self, obs: Mapping[str, np.ndarray], human: HumanInput) -> Decision:
        """Encode each sensor once, ask every policy, choose, and apply the label to the novice; a
        human label also teaches every policy's doubt whether its action was the person's."""
        latents = encode_views(self.encoders, obs)
        novice = self.novice.predict_latents(latents)
        experts = {name: expert.predict_latents(latents) for name, expert in self.experts.items()}
        if human.active:
            action = self._clip(np.array([human.linear, human.angular]))
            choice = self._human(action, experts, human)
        else:
            choice = self._autonomous(novice, experts, human)
        reason = choice.reason
        label = None
        if choice.label is not None:
            label = self._clip(choice.label)
            if choice.label_source == "human" and self.doubts:
                policies = (self.novice, *self.experts.values())
                teach_doubts(policies, latents, label, self.theta, self.agree_tol)
            reason += f"; novice {self.novice.update_latents(latents, label, self.theta)}"
        executed = self._clip(choice.action)
        if self.risk is not None:
            self.risk.tick(choice.source, latents, human.active, choice.queried)
        names = ("novice", *experts)
        preds = (novice, *experts.values())
        return Decision(
            strategy=self.name,
            source=choice.source,
            linear=float(executed[0]),
            angular=float(executed[1]),
            queried=choice.queried,
            label=None if label is None else (float(label[0]), float(label[1])),
            label_source=choice.label_source,
            policy_names=names,
            policy_linear=tuple(p.linear for p in preds),
            policy_angular=tuple(p.angular for p in preds),
            policy_variance=tuple(p.variance for p in preds),
            theta=self.theta,
            long_term_expert=self.long_term_expert or "",
            novice_size=self.novice.size,
            reason=reason,
        )

    def _human(self, action: np.ndarray, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        """Algorithm 1, l. 5-7: the human's action is executed and taught."""
        return _Choice(action, "human", "human in control", label_source="human", label=action)

    @abstractmethod
    def _autonomous(self, novice: Prediction, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        """The decision when the human is not in control."""

    def _ask(self, novice: Prediction, why: str) -> _Choice:
        """Nobody is trusted (source "none"): creep on with the novice's action scaled by
        ``slowdown`` and ask the human; no label."""
        return _Choice(
            self.slowdown * novice.action, "none", f"{why}: slow down, ask the human", queried=True
        )

    def _distance(self, a: np.ndarray, b: np.ndarray) -> float:
        """Largest difference of two actions, per component in units of the velocity limits."""
        return float(np.max(np.abs((a - b) / self.scale)))

    def _clip(self, action: np.ndarray) -> np.ndarray:
        return np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64)), -self.scale, self.scale)


class Lira(Strategy):
    """LIRA (Algorithm 1): novice if confident, else resolve the ambiguity between the experts."""

    name = "lira"

    def _human(self, action: np.ndarray, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        reason = "human in control"
        if human.long_term:
            confident = {k: p for k, p in experts.items() if p.confident(self.theta)}
            if confident:
                self.long_term_expert = min(
                    confident, key=lambda k: self._distance(confident[k].action, action)
                )
                reason += f"; long-term expert {self.long_term_expert} (closest to the correction)"
            else:
                self.long_term_expert = None
                reason += "; no confident expert for long-term"
        else:
            self.long_term_expert = None
        return _Choice(action, "human", reason, label_source="human", label=action)

    def _autonomous(self, novice: Prediction, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        dropped = ""
        if self.long_term_expert is not None and not human.long_term:
            dropped, self.long_term_expert = (
                f"long-term {self.long_term_expert} dropped (green released); ",
                None,
            )
        if novice.confident(self.theta):
            if self.long_term_expert is not None:
                dropped = f"long-term {self.long_term_expert} dropped (novice confident); "
                self.long_term_expert = None
            return _Choice(novice.action, "novice", dropped + "novice confident")
        if self.long_term_expert is not None:
            kept = experts[self.long_term_expert]
            if kept.confident(self.theta):
                return self._follow(self.long_term_expert, kept, "long-term expert, still confident")
            dropped = f"long-term {self.long_term_expert} dropped (no longer confident); "
            self.long_term_expert = None
        choice = self._resolve(novice, experts)
        return _Choice(
            choice.action,
            choice.source,
            dropped + choice.reason,
            choice.queried,
            choice.label_source,
            choice.label,
        )

    def _resolve(self, novice: Prediction, experts: dict[str, Prediction]) -> _Choice:
        """ResolveAmbiguity: one confident (or far more confident) expert, agreeing experts, or ask."""
        confident = {k: p for k, p in experts.items() if p.confident(self.theta)}
        if not confident:
            return self._ask(novice, "novice unsure, no expert confident")
        if len(confident) == 1:
            (name, pred) = next(iter(confident.items()))
            return self._follow(name, pred, "novice unsure, only this expert confident")
        best = min(confident, key=lambda k: confident[k].variance)
        if self._dominates(best, confident):
            return self._follow(best, confident[best], "novice unsure, this expert far more confident")
        actions = [p.action for p in confident.values()]
        spread = max(self._distance(a, b) for i, a in enumerate(actions) for b in actions[i + 1 :])
        if spread < self.agree_tol:
            mean = np.mean(actions, axis=0)
            why = f"novice unsure, confident experts agree (spread {spread:.2f})"
            return _Choice(mean, "average", why, label_source="average", label=mean)
        return self._ask(novice, f"novice unsure, confident experts disagree (spread {spread:.2f})")

    def _dominates(self, best: str, confident: dict[str, Prediction]) -> bool:
        """``best`` is far more confident: each other's s is above ``dominance`` * theta (it is well
        on its way to unsure) and ``best``'s is below ``dominance`` times it. Two experts that are both
        near their data (s ~ 0) are equally confident, whatever the ratio of two tiny numbers."""
        s_best = confident[best].variance
        others = [p.variance for k, p in confident.items() if k != best]
        return all(s >= self.dominance * self.theta and s_best < self.dominance * s for s in others)

    def _follow(self, name: str, pred: Prediction, why: str) -> _Choice:
        source = f"expert:{name}"
        return _Choice(pred.action, source, f"{why} ({name})", label_source=source, label=pred.action)


class NoExpert(Strategy):
    """Baseline: the novice alone, asking the human wherever it is unsure (HG-DAgger style)."""

    name = "no-expert"

    def _autonomous(self, novice: Prediction, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        if novice.confident(self.theta):
            return _Choice(novice.action, "novice", "novice confident")
        return self._ask(novice, "novice unsure")


class Averaging(Strategy):
    """Baseline: the experts' mean wherever the novice is unsure, taught to it; the human must step in."""

    name = "averaging"

    def _autonomous(self, novice: Prediction, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        if novice.confident(self.theta):
            return _Choice(novice.action, "novice", "novice confident")
        if not experts:
            return _Choice(np.zeros(2), "none", "novice unsure and no experts: stop")
        mean = np.mean([p.action for p in experts.values()], axis=0)
        return _Choice(mean, "average", "novice unsure: experts' mean", label_source="average", label=mean)


class NoviceAlone(Strategy):
    """Evaluation: the novice drives on its own whatever its confidence; nobody is asked, nothing learnt."""

    name = "novice-alone"
    person_watches = False  # nobody can step in: its ticks are no outcomes of the risk

    def decide(self, obs: Mapping[str, np.ndarray], human: HumanInput) -> Decision:
        """As every strategy, but with nobody at the gamepad."""
        return super().decide(obs, HumanInput())

    def _autonomous(self, novice: Prediction, experts: dict[str, Prediction], human: HumanInput) -> _Choice:
        return _Choice(novice.action, "novice", "evaluation: the novice alone")


# By name: the names ``teach.strategy`` takes (its choices in lira_hw/config.py, which the command
# lines offer) and each class's own ``name``, which its decisions carry; tests/test_config.py holds
# the two equal.
STRATEGIES: dict[str, type[Strategy]] = {cls.name: cls for cls in (Lira, NoExpert, Averaging)}


def make_strategy(
    name: str, experts: Sequence[GPPolicy], novice: GPPolicy, config: Mapping[str, Any]
) -> Strategy:
    """The strategy called ``name`` (``teach.strategy``: lira, no-expert or averaging)."""
    try:
        return STRATEGIES[name](experts, novice, config)
    except KeyError:
        raise ValueError(f"unknown strategy {name!r}; known: {', '.join(STRATEGIES)}") from None
