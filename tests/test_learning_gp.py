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
