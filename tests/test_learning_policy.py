"""Experts cloned from demonstrations, the novice built from them, and one tick from raw sensor values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lira_hw import config as config_mod
from lira_hw.interfaces import Frame, Scan
from lira_hw.learning import synthetic
from lira_hw.learning.gp import OnlineGP
from lira_hw.learning.observation import camera_view, lidar_view
from lira_hw.learning.policy import encode_views, make_novice, train_expert
from lira_hw.learning.strategy import HumanInput, make_strategy
from lira_hw.learning.two_scale_gp import TwoScaleGP

CONFIG = config_mod.defaults()
THETA = CONFIG["learning"]["theta"]


@pytest.fixture(scope="module")
def demos():
    rng = np.random.default_rng(5)
    return {
        "lidar": synthetic.lidar_demos(180, CONFIG, rng),
        "camera": synthetic.camera_demos(180, CONFIG, rng),
    }


@pytest.fixture(scope="module")
def experts(demos):
    return [train_expert(sensor, v[:150], a[:150], CONFIG) for sensor, (v, a) in demos.items()]


def test_experts_follow_their_demonstrations_on_unseen_views(demos, experts):
    for expert in experts:
        views, actions = demos[expert.name]
        predicted = np.array([expert.predict({expert.name: v}).action for v in views[150:]])
        error = np.sqrt(np.mean((predicted - actions[150:]) ** 2, axis=0))
        # better than the demonstrations' mean by a margin: with lengthscales capped at 2 latent
        # spreads (learning.expert_lengthscale_cap, the default) the cloned LiDAR expert's linear error
        # was 0.81 of the spread here (uncapped, within 0.7), its mean more local
        assert np.all(error < 0.85 * actions.std(axis=0)), (expert.name, error, actions.std(axis=0))
        variances = [expert.predict({expert.name: v}).variance for v in views[150:]]
        assert np.median(variances) < THETA  # confident where it was trained
        assert expert.size == 150 and expert.sensors == (expert.name,)


def test_an_experts_confidence_may_be_at_its_own_scale_beside_the_fitted_mean(demos):
    two_scales = {"learning.expert_lengthscale_cap": 0.0, "learning.expert_confidence_cap": 2.0}
    views, actions = demos["lidar"]
    expert = train_expert("lidar", views[:150], actions[:150], CONFIG.with_overrides(two_scales))
    gp = expert.gp
    assert isinstance(gp, TwoScaleGP)
    np.testing.assert_allclose(
        gp.confidence.lengthscales, np.minimum(gp.hyper.lengthscales, 2 * gp.inputs.std(0))
    )
    single = OnlineGP(gp.hyper, 2, gp.max_points, gp.inputs, gp.targets)  # the fitted scale alone
    x = np.array([expert.features(encode_views(expert.encoders, {"lidar": v})) for v in views[150:]])
    two, one = gp.predict(x), single.predict(x)
    np.testing.assert_allclose(two.mean, one.mean)  # the action: the fitted lengthscales'
    assert np.all(two.s >= one.s - 1e-12) and np.any(two.s > one.s)  # unsure sooner, never later


def test_an_experts_lengthscales_are_capped_by_default(experts):
    cap = CONFIG["learning"]["expert_lengthscale_cap"]
    for expert in experts:
        assert isinstance(expert.gp, OnlineGP) and cap > 0
        assert np.all(expert.gp.hyper.lengthscales <= cap * np.maximum(expert.gp.inputs.std(0), 1e-3) + 1e-9)


def test_novice_starts_empty_with_the_experts_hyperparameters(experts, demos):
    uncapped = CONFIG.with_overrides({"learning.novice_lengthscale_cap": 0.0})  # the experts' own
    novice = make_novice(experts, uncapped)
    assert novice.size == 0 and novice.sensors == ("lidar", "camera")
    expert_ls = np.concatenate([e.gp.hyper.lengthscales for e in experts])
    np.testing.assert_array_equal(novice.gp.hyper.lengthscales, expert_ls)
    spread = np.concatenate([e.gp.inputs.std(axis=0) for e in experts])
    cap = CONFIG["learning"]["novice_lengthscale_cap"]
    by_spread = make_novice(experts, CONFIG).gp.hyper  # the default: cap spreads of each latent
    np.testing.assert_allclose(by_spread.lengthscales, cap * spread)
    signal = np.mean([e.gp.hyper.signal_variance for e in experts])
    assert by_spread.signal_variance == pytest.approx(signal)
    assert by_spread.noise_variance == pytest.approx(np.mean([e.gp.hyper.noise_variance for e in experts]))
    noisy = make_novice(experts, CONFIG.with_overrides({"learning.novice_noise": 0.05})).gp.hyper
    assert noisy.noise_variance == pytest.approx(0.05 * signal)
    as_paper = CONFIG.with_overrides({"learning.novice_lengthscales": "experts"})
    capped = make_novice(experts, as_paper).gp.hyper
    np.testing.assert_allclose(capped.lengthscales, np.minimum(expert_ls, cap * spread))
    assert isinstance(novice.gp, OnlineGP)  # by default its confidence is its mean's own GP's
    two = make_novice(experts, as_paper.with_overrides({"learning.novice_confidence_cap": 1.0}))
    np.testing.assert_allclose(two.gp.confidence.lengthscales, np.minimum(expert_ls, spread))
    np.testing.assert_allclose(two.gp.hyper.lengthscales, capped.lengthscales)
    first = novice.predict({s: demos[s][0][0] for s in demos})
    assert first.variance == 1.0 and np.all(first.action == 0)


def test_one_tick_from_a_scan_and_a_frame(experts):
    novice = make_novice(experts, CONFIG)
    strategy = make_strategy("lira", experts, novice, CONFIG)
    ranges = np.full(360, 2.0)
    scan = Scan(0.0, -math.pi, 2 * math.pi / 360, ranges)
    image = np.full((48, 64, 3), 200, np.uint8)
    image[:, 28:36] = 20  # a dark line straight ahead
    obs = {"lidar": lidar_view(scan, CONFIG), "camera": camera_view(Frame(0.0, image), CONFIG)}
    d = strategy.decide(obs, HumanInput(active=True, linear=0.15, angular=0.3))
    assert d.source == "human" and d.novice_size == 1 and d.policy_names == ("novice", "lidar", "camera")
    d = strategy.decide(obs, HumanInput())
    assert d.source == "novice" and d.linear == pytest.approx(0.15, abs=0.01)


def test_novice_taught_on_a_clear_way_is_unsure_where_only_the_lidar_sees_something_new(experts, demos):
    """The paper's Fig. 5 B: the camera's view is one it was taught at, but an obstacle stands in the
    LiDAR's: the novice must not carry on with what it learnt on the clear way."""
    lidar_views, _ = demos["lidar"]
    clear = lidar_views[np.argmax(lidar_views.min(axis=1))]  # the emptiest scan
    busy = lidar_views[np.argmin(lidar_views.min(axis=1))]  # an obstacle close ahead
    novice = make_novice(experts, CONFIG)
    for frame, action in zip(demos["camera"][0][:40], demos["camera"][1][:40], strict=True):
        novice.update({"lidar": clear, "camera": frame}, action, THETA)
    taught = {"lidar": clear, "camera": demos["camera"][0][0]}
    assert novice.predict(taught).confident(THETA)
    assert not novice.predict({**taught, "lidar": busy}).confident(THETA)
