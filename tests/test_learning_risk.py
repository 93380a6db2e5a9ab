"""The novice's risk (``learning.risk_horizon``): the views it drove just before the person stepped in
unasked make it unsure there, so that next time it asks; views no takeover followed stay trusted.
Same 1-D features as test_learning_strategy: a situation is a point (lidar feature, camera feature)."""

from __future__ import annotations

import numpy as np
import pytest
from test_learning_strategy import CONFIG, FAR, STRAIGHT, THETA, TURN, expert, human, obs

from lira_hw.learning.policy import make_novice
from lira_hw.learning.strategy import NoviceAlone, make_strategy

RISKY = CONFIG.with_overrides({"learning.risk_horizon": 1.0})  # 5 ticks at 5 Hz


def _taught(config, where=((2.0, 2.0), (3.0, 3.0))):
    """LIRA with a novice the person taught at ``where`` (the experts know neither view)."""
    experts = [expert("lidar", lambda x: STRAIGHT), expert("camera", lambda x: STRAIGHT)]
    strategy = make_strategy("lira", experts, make_novice(experts, config), config)
    for view in where:
        for _ in range(3):
            strategy.decide(obs(*view), human(STRAIGHT))
    for _ in range(3):  # the person lets go; the robot drives on
        strategy.decide(obs(9.0, 9.0), human())
    return strategy


def test_views_before_an_unasked_takeover_become_unsure_and_the_robot_asks_there() -> None:
    lira = _taught(RISKY)
    assert lira.novice.predict(obs(2.0, 2.0)).variance < THETA
    for _ in range(4):
        assert lira.decide(obs(2.0, 2.0), human()).source == "novice"  # confident: nobody asked
    before = lira.risk.takeovers
    lira.decide(obs(2.0, 2.0), human(STRAIGHT))  # the person steps in unasked
    lira.decide(obs(9.0, 9.0), human())
    assert lira.risk.takeovers == before + 1
    assert lira.novice.predict(obs(2.0, 2.0)).variance >= THETA
    assert lira.decide(obs(2.0, 2.0), human()).queried
    assert lira.novice.predict(obs(3.0, 3.0)).variance < THETA  # far from the takeover: trusted still


def test_views_no_takeover_followed_stay_trusted_and_an_answer_is_not_a_takeover() -> None:
    lira = _taught(RISKY)
    for _ in range(12):
        assert lira.decide(obs(3.0, 3.0), human()).source == "novice"
    assert lira.novice.doubt.n > 0  # outcomes 0: driven there and nobody stepped in
    asked = lira.decide(obs(7.0, 7.0), human())  # a view nobody taught: the robot asks
    assert asked.queried
    before = lira.risk.takeovers
    lira.decide(obs(7.0, 7.0), human(STRAIGHT))  # the person answers
    assert lira.risk.takeovers == before
    assert lira.novice.predict(obs(3.0, 3.0)).variance < THETA


def test_no_risk_by_default() -> None:
    lira = _taught(CONFIG)
    assert lira.risk is None and lira.novice.doubt is None


def test_a_takeover_carries_as_far_as_the_cap_says() -> None:
    wide = _taught(RISKY)
    narrow = _taught(RISKY.with_overrides({"learning.risk_lengthscale_cap": 0.5}))
    spread = np.linspace(0.0, 1.0, 41).std()  # each expert's one latent
    np.testing.assert_allclose(narrow.novice.doubt.lengthscales, [0.5 * spread] * 2)
    np.testing.assert_allclose(wide.novice.doubt.lengthscales, wide.novice.gp.hyper.lengthscales)


def test_a_lap_of_the_novice_alone_teaches_its_risk_nothing() -> None:
    lira = _taught(RISKY)
    outcomes = lira.novice.doubt.n
    alone = NoviceAlone(list(lira.experts.values()), lira.novice, RISKY)
    for _ in range(12):  # nobody watches, so nobody can step in: no view is shown safe
        assert alone.decide(obs(3.0, 3.0), human()).source == "novice"
    assert alone.risk is None and lira.novice.doubt.n == outcomes


@pytest.mark.parametrize(("policies", "then"), [("novice", "expert:lidar"), ("all", "none")])
def test_with_every_policys_risk_an_expert_taken_over_from_is_not_followed_there_again(policies, then):
    config = RISKY.with_overrides({"learning.risk_policies": policies})
    experts = [expert("lidar", lambda x: STRAIGHT), expert("camera", lambda x: STRAIGHT)]
    lira = make_strategy("lira", experts, make_novice(experts, config), config)
    for scan in (0.1, 0.4, 0.7):  # only the LiDAR expert knows these views: LIRA follows it
        assert lira.decide(obs(scan, FAR), human()).source == "expert:lidar"
    lira.decide(obs(0.7, FAR), human(TURN))  # the person steps in unasked
    lira.decide(obs(9.0, 9.0), human())
    assert lira.risk.takeovers == 1
    assert lira.decide(obs(0.4, FAR + 3), human()).source == then  # a scan it was taken from
