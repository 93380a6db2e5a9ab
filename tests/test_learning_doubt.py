"""A policy's doubt: where the person's labels showed it wrong it is unsure, however near its data."""

from __future__ import annotations

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.learning.doubt import Doubt
from lira_hw.learning.gp import Hyperparameters, OnlineGP
from lira_hw.learning.policy import GPPolicy, give_doubts, make_novice, teach_doubts

CONFIG = config_mod.defaults()
THETA, TOL = CONFIG["learning"]["theta"], CONFIG["learning"]["agree_tol"]
SCALE = np.array([0.2, 3.66])


class Feature:
    sensor, latent = "lidar", 1

    def encode(self, views: np.ndarray) -> np.ndarray:
        return np.asarray(views, dtype=np.float64).reshape(len(views), 1)


def straight_ahead(doubt: Doubt | None) -> GPPolicy:
    """Taught to drive straight at full speed on [0, 1] of its 1-D view."""
    xs = np.linspace(0.0, 1.0, 21)[:, None]
    gp = OnlineGP(Hyperparameters([0.1], 1.0, 1e-4), 2, 100, xs, np.tile([1.0, 0.0], (21, 1)))
    return GPPolicy("lidar", {"lidar": Feature()}, gp, SCALE, doubt)


def at(x: float) -> dict[str, np.ndarray]:
    return {"lidar": np.array([x])}


def test_a_doubt_is_the_share_of_wrong_outcomes_near_a_view_and_nothing_far_from_them():
    doubt = Doubt(np.array([0.1]))
    assert doubt.at(np.array([0.3])) == 0.0  # nothing seen: no doubt (the variance covers the unknown)
    doubt.learn(np.array([0.3]), True, THETA)
    assert doubt.at(np.array([0.3])) == pytest.approx(0.5)  # one wrong: even odds
    assert doubt.at(np.array([0.9])) < 1e-6  # six lengthscales away it says nothing
    doubt.learn(np.array([0.3]), False, THETA)
    assert doubt.at(np.array([0.3])) == pytest.approx(1 / 3)  # one wrong, one right
    for _ in range(50):  # judged again and again at one view: the data stop growing
        doubt.learn(np.array([0.3]), False, THETA)
    assert doubt.n < 10 and doubt.at(np.array([0.3])) < THETA


def test_a_policy_shown_wrong_is_unsure_there_and_stays_confident_where_it_was_right():
    policy = straight_ahead(Doubt(np.array([0.1])))
    latents = {"lidar": np.array([0.3])}
    assert policy.predict(at(0.3)).variance < 1e-3  # next to its data: the variance alone says sure
    person = [0.06, 1.0]  # slow, turning: far from full speed straight ahead
    assert all(policy.judge_latents(latents, person, THETA, TOL) for _ in range(3))
    assert policy.predict(at(0.3)).variance > 0.7  # shown wrong three times: unsure
    assert policy.gp.predict(np.array([0.3])).s[0] < 1e-3  # though its data are as near as ever
    assert policy.judge_latents({"lidar": np.array([0.7])}, [0.2, 0.1], THETA, TOL) is False
    assert policy.predict(at(0.7)).variance < THETA  # right there: still confident
    # a view it was never taught is not judged: its variance already says it does not know
    assert policy.judge_latents({"lidar": np.array([3.0])}, person, THETA, TOL) is None
    assert policy.doubt.n == 4
    assert straight_ahead(None).judge_latents(latents, person, THETA, TOL) is None  # no doubt: as the paper


def test_a_novice_gets_a_doubt_on_the_experts_latents_only_when_asked_for():
    experts = [straight_ahead(None)]
    assert make_novice(experts, CONFIG).doubt is None  # the default: the variance alone
    novice = make_novice(experts, CONFIG.with_overrides({"learning.doubt_lengthscale_cap": 1.0}))
    spread = np.linspace(0.0, 1.0, 21).std()
    np.testing.assert_allclose(novice.doubt.lengthscales, [min(0.1, spread)])  # capped at one spread
    assert novice.doubt.n == 0


@pytest.mark.parametrize(("policies", "expert_doubts"), [("all", True), ("novice", False)])
def test_doubt_policies_says_whether_the_experts_learn_a_doubt_beside_the_novice(policies, expert_doubts):
    config = CONFIG.with_overrides(
        {"learning.doubt_lengthscale_cap": 1.0, "learning.doubt_policies": policies}
    )
    expert = straight_ahead(None)
    novice = make_novice([expert], config)
    give_doubts([expert], novice, config)
    assert novice.doubt is not None
    assert (expert.doubt is not None) == expert_doubts
    person = np.array([0.0, 3.66])  # a hard turn where both drive straight on: wrong
    teach_doubts((novice, expert), at(0.5), person, THETA, TOL)
    assert expert.predict_latents(at(0.5)).confident(THETA) != expert_doubts
    assert (novice.doubt.n, 0 if expert.doubt is None else expert.doubt.n) == (0, int(expert_doubts))
