"""The online GP posterior equals GPflow's, and Eq. 3 and the data cap behave as the paper says.

GPflow is the reference: every check builds a fresh ``gpflow.models.GPR`` on the same data with the
same hyperparameters and compares ``predict_f`` and ``predict_y`` (mean and variance) to 1e-8.
"""

from __future__ import annotations

import gpflow
import numpy as np
import pytest
import tensorflow as tf

from lira_hw.learning.gp import Hyperparameters, OnlineGP, fit_hyperparameters
from lira_hw.learning.policy import GPPolicy
from lira_hw.learning.two_scale_gp import TwoScaleGP

TOL = 1e-8
NOISE = 0.01


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(7)
    X = rng.uniform(-1, 1, (110, 3))
    Y = np.c_[np.sin(3 * X[:, 0]) * X[:, 1], np.cos(2 * X[:, 2])] + rng.normal(0, NOISE**0.5, (110, 2))
    Xt = np.vstack([rng.uniform(-1.2, 1.2, (20, 3)), [[4.0, 4.0, 4.0]]])  # the last one far away
    return X, Y, Xt


@pytest.fixture(scope="module")
def hyper(data) -> Hyperparameters:
    X, Y, _ = data
    return fit_hyperparameters(X[:60], Y[:60])


@pytest.fixture(scope="module")
def gpflow_predict(hyper):
    """(X, Y, Xt) -> GPflow's predict_f and predict_y (means and variances) of a GPR on (X, Y).

    A fresh ``gpflow.models.GPR`` per call, traced once by ``tf.function`` (eager GPflow takes
    ~0.3 s a model, and these tests build 60 of them).
    """
    kernel = gpflow.kernels.SquaredExponential(
        variance=hyper.signal_variance, lengthscales=hyper.lengthscales
    )
    likelihood, zero = gpflow.likelihoods.Gaussian(hyper.noise_variance), gpflow.functions.Zero()
    specs = [tf.TensorSpec([None, 3], tf.float64), tf.TensorSpec([None, 2], tf.float64)]

    @tf.function(input_signature=[*specs, specs[0]])
    def predict(X, Y, Xt):
        model = gpflow.models.GPR((X, Y), kernel=kernel, likelihood=likelihood, mean_function=zero)
        return (*model.predict_f(Xt), *model.predict_y(Xt))

    return lambda X, Y, Xt: [t.numpy() for t in predict(X, Y, Xt)]


def parity_error(gp: OnlineGP, reference, X, Y, Xt) -> float:
    """Largest absolute difference to GPflow over means and variances of f and y."""
    ours = gp.predict(Xt)
    f_mean, f_var, y_mean, y_var = reference(X, Y, Xt)
    return max(
        np.abs(ours.mean - f_mean).max(),
        np.abs(ours.mean - y_mean).max(),
        np.abs(ours.var_f[:, None] - f_var).max(),
        np.abs(ours.var_y[:, None] - y_var).max(),
    )


def test_fit_finds_the_noise_and_relevant_inputs(hyper):
    assert NOISE / 3 < hyper.noise_variance < NOISE * 3
    assert hyper.dim == 3 and hyper.signal_variance > 0.1


def test_posterior_equals_gpflow_after_fitting(data, hyper, gpflow_predict):
    X, Y, Xt = data
    gp = OnlineGP(hyper, 2, 500, X[:60], Y[:60])
    assert parity_error(gp, gpflow_predict, X[:60], Y[:60], Xt) < TOL


def test_posterior_equals_gpflow_after_each_of_50_added_points(data, hyper, gpflow_predict):
    X, Y, Xt = data
    gp = OnlineGP(hyper, 2, 500, X[:60], Y[:60])
    worst = 0.0
    for i in range(60, 110):
        if i % 2:
            gp.predict(X[i])  # the update then reuses this prediction's solve
        gp.add(X[i], Y[i])
        worst = max(worst, parity_error(gp, gpflow_predict, X[: i + 1], Y[: i + 1], Xt))
    assert gp.n == 110
    assert worst < TOL


def test_posterior_equals_gpflow_after_eq3_corrections(data, hyper, gpflow_predict):
    X, Y, Xt = data
    gp = OnlineGP(hyper, 2, 500, X[:60], Y[:60])
    rng = np.random.default_rng(1)
    expected = Y[:60].copy()
    kernel = gpflow.kernels.SquaredExponential(
        variance=hyper.signal_variance, lengthscales=hyper.lengthscales
    )
    for _ in range(10):
        x, a = rng.uniform(-1, 1, (1, 3)), rng.uniform(-1, 1, 2)
        mu = gpflow_predict(X[:60], expected, x)[0][0]  # GPflow's mean at x before the correction
        expected += kernel(X[:60], x).numpy() / (hyper.signal_variance + hyper.noise_variance) * (a - mu)
        gp.correct(x[0], a)
        assert parity_error(gp, gpflow_predict, X[:60], expected, Xt) < TOL
    np.testing.assert_allclose(gp.targets, expected, atol=TOL, rtol=0)
    assert gp.n == 60


def test_normalised_variance_is_0_at_the_data_and_1_far_away(data, hyper):
    X, Y, Xt = data
    gp = OnlineGP(hyper, 2, 500, X[:60], Y[:60])
    near, far = gp.predict(X[:60]), gp.predict(Xt[-1])
    assert near.s.max() < 0.05 and far.s[0] == pytest.approx(1.0)
    np.testing.assert_allclose(near.var_y - near.var_f, hyper.noise_variance)


@pytest.fixture
def toy() -> OnlineGP:
    """1-D: flat zero labels on [0, 10], lengthscale 1."""
    xs = np.linspace(0, 10, 41)[:, None]
    return OnlineGP(Hyperparameters([1.0], 1.0, 0.01), 1, 100, xs, np.zeros((41, 1)))


def test_eq3_moves_the_prediction_toward_the_label_and_leaves_far_points(toy):
    before_far = toy.predict(np.array([8.0])).mean[0, 0]
    toy.correct(np.array([2.0]), np.array([1.0]))
    at, near, far = (toy.predict(np.array([v])).mean[0, 0] for v in (2.0, 2.5, 8.0))
    assert 0.5 < at < 1.0  # toward the label, not past it
    assert 0 < near < at
    assert abs(far - before_far) < 1e-4  # 6 lengthscales away: moved by ~1e-5, vs ~0.7 at x
    toy.correct(np.array([2.0]), np.array([1.0]))
    assert toy.predict(np.array([2.0])).mean[0, 0] > at  # repeated labels converge on it
    assert toy.n == 41  # corrections never grow the data


def test_the_cap_turns_additions_into_corrections():
    gp = OnlineGP(Hyperparameters([1.0], 1.0, 0.01), 2, 3)
    policy = GPPolicy("p", {"f": _Feature()}, gp, [1.0, 1.0])
    results = [policy.update_latents({"f": np.array([10.0 * i])}, [0.5, 0.5], 0.4) for i in range(4)]
    assert results == ["added", "added", "added", "corrected (data full)"]
    assert gp.n == 3 and gp.full
    with pytest.raises(ValueError, match="max_points"):
        gp.add(np.array([99.0]), np.array([0.0, 0.0]))


class _Feature:
    sensor, latent = "f", 1

    def encode(self, views):
        return np.asarray(views, dtype=np.float64).reshape(len(views), 1)


def test_bad_inputs_are_refused(toy):
    with pytest.raises(ValueError, match="finite"):
        toy.add(np.array([np.nan]), np.array([0.0]))
    with pytest.raises(ValueError, match="columns"):
        toy.predict(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="> 0"):
        Hyperparameters([1.0, -1.0], 1.0, 0.1)


def test_a_two_scale_gp_acts_on_the_long_lengthscales_and_doubts_on_the_short(data, hyper):
    """Its mean is that of a GP with the mean's hyperparameters, its s that of a GP with the
    confidence's, after additions and Eq. 3 corrections (which change no variance)."""
    X, Y, Xt = data
    short = Hyperparameters(hyper.lengthscales / 3, hyper.signal_variance, hyper.noise_variance)
    gp = TwoScaleGP(hyper, short, 2, 500, X[:60], Y[:60])
    along, doubt = OnlineGP(hyper, 2, 500, X[:60], Y[:60]), OnlineGP(short, 2, 500, X[:60], Y[:60])
    rng = np.random.default_rng(3)
    for i in range(60, 80):
        for g in (gp, along, doubt):
            g.add(X[i], Y[i])
        x, a = rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 2)
        for g in (gp, along):
            g.correct(x, a)
    ours = gp.predict(Xt)
    np.testing.assert_allclose(ours.mean, along.predict(Xt).mean, atol=TOL, rtol=0)
    np.testing.assert_allclose(ours.s, doubt.predict(Xt).s, atol=TOL, rtol=0)
    assert gp.n == 80 and np.array_equal(gp.targets, along.targets)
    copy = gp.like(gp.arrays())
    np.testing.assert_allclose(copy.predict(Xt).s, ours.s, atol=TOL, rtol=0)
    with pytest.raises(ValueError, match="dim"):
        TwoScaleGP(hyper, Hyperparameters([1.0], 1.0, 0.01), 2, 500)


def test_a_label_carries_further_than_the_confidence_in_it():
    """1-D, taught once at 0: one lengthscale away (the confidence's) the label still carries (the
    mean's lengthscale is 3) but the policy is unsure there; a single GP at 3 would be confident."""
    mean, confidence = Hyperparameters([3.0], 1.0, 0.01), Hyperparameters([1.0], 1.0, 0.01)
    gp, single = TwoScaleGP(mean, confidence, 1, 10), OnlineGP(mean, 1, 10)
    for g in (gp, single):
        g.add(np.array([0.0]), np.array([1.0]))
    there, alone = gp.predict(np.array([1.0])), single.predict(np.array([1.0]))
    assert there.mean[0, 0] > 0.9 and there.s[0] > 0.5
    assert alone.s[0] < 0.2 and there.mean[0, 0] == pytest.approx(alone.mean[0, 0])


def test_each_scale_keeps_a_taught_view_only_where_it_was_unsure():
    """Taught along a line every half lengthscale of the mean: the mean, confident there after its
    first points, corrects instead of adding (its data stay sparse); the confidence adds them all."""
    mean, confidence = Hyperparameters([3.0], 1.0, 0.01), Hyperparameters([0.2], 1.0, 0.01)
    gp = TwoScaleGP(mean, confidence, 1, 100)
    outcomes = [gp.learn(np.array([x]), np.array([1.0]), 0.2) for x in np.arange(0.0, 6.0, 0.5)]
    assert outcomes[0] == "added" and outcomes.count("added") == gp.n < 6
    assert gp.confidence_gp.n == 12 and np.all(gp.predict(np.arange(0.0, 6.0, 0.5)[:, None]).s < 0.2)
    saved = gp.like(gp.arrays())
    assert saved.n == gp.n and saved.confidence_gp.n == 12
