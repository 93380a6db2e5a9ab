"""GP regression for the policies: hyperparameters fitted with GPflow, prediction and updates in numpy.

The outputs of one policy (linear and angular velocity, in units of their limits) share one kernel
(ARD squared exponential) and one noise variance, so one Cholesky factor serves both: the posterior
variance, and with it the confidence, is the same for every output. GPflow is imported only by
``fit_hyperparameters`` and ``to_gpflow`` (``import_gpflow``); the online posterior needs numpy and
scipy alone.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from lira_hw import library_noise
from lira_hw.learning._blas import forward_solve

D2_NEGLIGIBLE = 2 * 150 * math.log(10)  # squared scaled distance where k falls below 1e-150 of its peak


@dataclass(frozen=True)
class Hyperparameters:
    """ARD squared-exponential kernel and Gaussian noise: one lengthscale per input dimension."""

    lengthscales: np.ndarray
    signal_variance: float
    noise_variance: float

    def __post_init__(self) -> None:
        ls = np.asarray(self.lengthscales, dtype=np.float64).reshape(-1)
        object.__setattr__(self, "lengthscales", ls)
        values = (*ls, self.signal_variance, self.noise_variance)
        if ls.size == 0 or not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError(f"hyperparameters must be finite and > 0, got {self}")

    @property
    def dim(self) -> int:
        """Input dimension."""
        return int(self.lengthscales.size)

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-able values."""
        return {
            "lengthscales": [float(v) for v in self.lengthscales],
            "signal_variance": float(self.signal_variance),
            "noise_variance": float(self.noise_variance),
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> Hyperparameters:
        """The inverse of ``to_dict``."""
        return cls(
            np.asarray(data["lengthscales"], dtype=np.float64),
            float(data["signal_variance"]),  # type: ignore[arg-type]
            float(data["noise_variance"]),  # type: ignore[arg-type]
        )


def import_gpflow() -> ModuleType:
    """GPflow, with TensorFlow under it loaded and its devices probed without their noise on stderr."""
    if "gpflow" in sys.modules:
        return sys.modules["gpflow"]
    with library_noise.filtered():
        import gpflow
        import tensorflow as tf

        tf.config.list_physical_devices()  # the CUDA probe logs its failure here, inside the filter
    return gpflow


def fit_hyperparameters(
    X: np.ndarray, Y: np.ndarray, *, seed: int = 0, max_points: int = 500, maxiter: int = 300
) -> Hyperparameters:
    """Maximise GPflow's GPR marginal likelihood (ARD SE kernel, L-BFGS-B) over all columns of Y.

    At most ``max_points`` rows (a seeded random subset) enter the fit: the fit is O(N^3) per step.
    """
    gpflow = import_gpflow()  # heavy: only where fitting happens
    import tensorflow as tf

    X, Y = _as_data(X, Y)
    if len(X) < 2:
        raise ValueError(f"need at least 2 points to fit hyperparameters, got {len(X)}")
    if len(X) > max_points:
        rows = np.sort(np.random.default_rng(seed).choice(len(X), max_points, replace=False))
        X, Y = X[rows], Y[rows]
    tf.random.set_seed(seed)
    spread = X.std(axis=0)
    y_var = max(float(np.mean(Y**2)), 1e-4)
    kernel = gpflow.kernels.SquaredExponential(
        variance=y_var, lengthscales=np.where(spread > 1e-6, spread, 1.0) * math.sqrt(X.shape[1])
    )
    model = gpflow.models.GPR((X, Y), kernel=kernel, noise_variance=0.1 * y_var)
    gpflow.optimizers.Scipy().minimize(
        model.training_loss, model.trainable_variables, method="L-BFGS-B", options={"maxiter": maxiter}
    )
    return Hyperparameters(
        np.array(kernel.lengthscales.numpy(), dtype=np.float64).reshape(-1) * np.ones(X.shape[1]),
        float(kernel.variance.numpy()),
        float(model.likelihood.variance.numpy()),
    )


def to_gpflow(gp: OnlineGP):  # -> gpflow.models.GPR
    """A GPflow GPR holding the same data and hyperparameters (for checks and benchmarks)."""
    gpflow = import_gpflow()
    h = gp.hyper
    kernel = gpflow.kernels.SquaredExponential(variance=h.signal_variance, lengthscales=h.lengthscales)
    # A fitted noise can sit on GPflow's default lower bound, which a parameter may not equal.
    likelihood = gpflow.likelihoods.Gaussian(h.noise_variance, variance_lower_bound=h.noise_variance / 2)
    return gpflow.models.GPR((gp.inputs.copy(), gp.targets.copy()), kernel=kernel, likelihood=likelihood)


@dataclass(frozen=True)
class GPPrediction:
    """Posterior at M inputs: mean per output (M x P); variance of f and of y (M,); normalised s (M,)."""

    mean: np.ndarray
    var_f: np.ndarray
    var_y: np.ndarray
    s: np.ndarray


@dataclass(frozen=True)
class _Cached:
    """The last single-input prediction and the vectors an update at the same x reuses."""

    x: np.ndarray
    kstar: np.ndarray
    v: np.ndarray
    prediction: GPPrediction


class OnlineGP:
    """Exact GP posterior on a Cholesky factor that grows by one row per added point.

    State: inputs X (n x D), targets Y (n x P), the lower factor L of K + noise*I, and the whitened
    weights Z = L^-1 Y (the usual alpha is L^-T Z). Prediction costs one forward substitution
    (v = L^-1 k*): mean = v^T Z, var_f = k** - v^T v. Adding a point appends v as L's new row;
    Eq. 3 changes Y by k* c^T, hence Z by v c^T: both are O(n) given the v of the last prediction.
    """

    def __init__(
        self,
        hyper: Hyperparameters,
        n_outputs: int,
        max_points: int,
        X: np.ndarray | None = None,
        Y: np.ndarray | None = None,
    ) -> None:
        if max_points < 1 or n_outputs < 1:
            raise ValueError("max_points and n_outputs must be >= 1")
        self.hyper = hyper
        self.n_outputs = int(n_outputs)
        self.max_points = int(max_points)
        self._inv_ls = 1.0 / hyper.lengthscales
        self._n = 0
        self._alloc(min(self.max_points, 64))
        self._cache: _Cached | None = None
        if X is not None and Y is not None:
            self.reset(X, Y)

    # -- state ------------------------------------------------------------------------------------

    @property
    def n(self) -> int:
        """Number of stored points."""
        return self._n

    @property
    def full(self) -> bool:
        """True when ``max_points`` points are stored: ``add`` would refuse."""
        return self._n >= self.max_points

    @property
    def dim(self) -> int:
        """Input dimension."""
        return self.hyper.dim

    @property
    def inputs(self) -> np.ndarray:
        """Stored inputs (n x D), a read-only view."""
        view = self._X[: self._n]
        view.flags.writeable = False
        return view

    @property
    def targets(self) -> np.ndarray:
        """Stored targets (n x P), a read-only view."""
        view = self._Y[: self._n]
        view.flags.writeable = False
        return view

    def reset(self, X: np.ndarray, Y: np.ndarray) -> None:
        """Replace the data by (X, Y) and factorise from scratch (O(n^3))."""
        X, Y = _as_data(X, Y, self.dim, self.n_outputs)
        if len(X) > self.max_points:
            raise ValueError(f"{len(X)} points exceed max_points={self.max_points}")
        n = len(X)
        self._n = 0
        self._alloc(min(self.max_points, max(64, n + n // 2)))  # room to grow without a copy
        self._X[:n], self._Y[:n] = X, Y
        self._Xs[:n] = X * self._inv_ls
        K = self._kernel(self._Xs[:n], self._Xs[:n]) + self.hyper.noise_variance * np.eye(n)
        self._L[:n, :n] = np.linalg.cholesky(K) if n else K
        self._n = n
        self._Z[:n] = forward_solve(self._L, n, Y.T).T
        self._cache = None

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the data, as saved: inputs X and targets Y."""
        return {"X": np.array(self.inputs), "Y": np.array(self.targets)}

    def like(self, arrays: dict[str, np.ndarray], hyper: Hyperparameters | None = None) -> OnlineGP:
        """A GP of this kind and cap holding ``arrays`` (as ``arrays()`` gives), with ``hyper`` or these."""
        return OnlineGP(hyper or self.hyper, self.n_outputs, self.max_points, arrays["X"], arrays["Y"])

    # -- posterior --------------------------------------------------------------------------------

    def predict(self, x: np.ndarray) -> GPPrediction:
        """Posterior at one input (D,) or a batch (M x D).

        The last single-input prediction is kept until the data changes: asking again at the same x,
        or adding or correcting there, costs no further solve.
        """
        x = np.asarray(x, dtype=np.float64)
        single = x.ndim == 1
        if single and self._cache is not None and np.array_equal(self._cache.x, x):
            return self._cache.prediction
        xs = np.atleast_2d(x)
        if xs.shape[1] != self.dim:
            raise ValueError(f"input must have {self.dim} columns, got {xs.shape}")
        n, h = self._n, self.hyper
        kstar = self._kernel(xs * self._inv_ls, self._Xs[:n])  # M x n
        V = forward_solve(self._L, n, kstar)  # M x n, rows v = L^-1 k*
        mean = V @ self._Z[:n]
        var_f = np.maximum(h.signal_variance - np.einsum("ij,ij->i", V, V), 0.0)
        var_y = var_f + h.noise_variance
        # s = (var_y - noise) / signal_var: 0 next to data, 1 far from it.
        s = np.clip((var_y - h.noise_variance) / h.signal_variance, 0.0, 1.0)
        prediction = GPPrediction(mean, var_f, var_y, s)
        if single:
            self._cache = _Cached(x.copy(), kstar[0], V[0], prediction)
        return prediction

    # -- updates ----------------------------------------------------------------------------------

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        """Append (x, y), extending the factor by one row (O(n) after a prediction at x, else O(n^2))."""
        if self.full:
            raise ValueError(f"the GP holds max_points={self.max_points} points")
        x, y = self._point(x, y)
        _, v, mean = self._at(x)
        n = self._n
        if n + 1 > self._L.shape[0]:
            self._alloc(min(self.max_points, 2 * self._L.shape[0]))
        h = self.hyper
        diag = math.sqrt(max(h.signal_variance + h.noise_variance - float(v @ v), h.noise_variance))
        self._L[n, :n], self._L[n, n] = v, diag
        self._Z[n] = (y - mean) / diag
        self._X[n], self._Xs[n], self._Y[n] = x, x * self._inv_ls, y
        self._n = n + 1
        self._cache = None

    def learn(self, x: np.ndarray, y: np.ndarray, theta: float) -> str:
        """Where unsure (s >= theta) add the point; else correct the data (paper Eq. 3).

        Full, the label is applied as an Eq. 3 correction, so the data stop growing but still follow
        the teacher. Returns "added", "corrected" or "corrected (data full)".
        """
        if self.predict(x).s[0] < theta:
            self.correct(x, y)
            return "corrected"
        if self.full:
            self.correct(x, y)
            return "corrected (data full)"
        self.add(x, y)
        return "added"

    def correct(self, x: np.ndarray, a: np.ndarray) -> None:
        """Paper Eq. 3: y_i += k(x_i, x) / (signal_var + noise) * (a - mu(x)) for every stored i.

        X and the factor are unchanged; the weights follow in O(n P) as Z += v c^T.
        """
        x, a = self._point(x, a)
        kstar, v, mean = self._at(x)
        n = self._n
        c = (a - mean) / (self.hyper.signal_variance + self.hyper.noise_variance)
        self._Y[:n] += np.outer(kstar, c)
        self._Z[:n] += np.outer(v, c)
        self._cache = None

    # -- internals --------------------------------------------------------------------------------

    def _kernel(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        """k between scaled inputs A (M x D) and B (N x D)."""
        if len(A) == 1:
            diff = B - A[0]
            d2 = np.einsum("ij,ij->i", diff, diff)[None, :]
        else:
            d2 = (A**2).sum(1)[:, None] + (B**2).sum(1)[None, :] - 2.0 * A @ B.T
            np.maximum(d2, 0.0, out=d2)
        # Beyond D2_NEGLIGIBLE k is below 1e-150 of the signal variance: zero, exactly. The values
        # would be subnormal floats soon after, and arithmetic on those is ~100x slower on x86.
        return self.hyper.signal_variance * np.exp(-0.5 * np.where(d2 > D2_NEGLIGIBLE, np.inf, d2))

    def _at(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """k*, v = L^-1 k* and the mean at x, from the last prediction when it was at x."""
        self.predict(x)
        assert self._cache is not None
        return self._cache.kstar, self._cache.v, self._cache.prediction.mean[0]

    def _point(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        y = np.asarray(y, dtype=np.float64).reshape(-1)
        if x.size != self.dim or y.size != self.n_outputs:
            raise ValueError(f"need x of size {self.dim} and y of size {self.n_outputs}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("x and y must be finite")
        return x, y

    def _alloc(self, capacity: int) -> None:
        """(Re)allocate the buffers for ``capacity`` points, keeping the first n."""
        n, d, p = self._n, self.dim, self.n_outputs
        old = getattr(self, "_L", None)
        L, Z = np.zeros((capacity, capacity)), np.zeros((capacity, p))
        X, Xs, Y = np.zeros((capacity, d)), np.zeros((capacity, d)), np.zeros((capacity, p))
        if old is not None and n:
            L[:n, :n] = self._L[:n, :n]
            Z[:n], X[:n], Xs[:n], Y[:n] = self._Z[:n], self._X[:n], self._Xs[:n], self._Y[:n]
        self._L, self._Z, self._X, self._Xs, self._Y = L, Z, X, Xs, Y


def _as_data(
    X: np.ndarray, Y: np.ndarray, dim: int | None = None, outputs: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    if Y.ndim == 1:
        Y = Y[:, None]
    if X.ndim != 2 or Y.ndim != 2 or len(X) != len(Y):
        raise ValueError(f"X must be N x D and Y N x P, got {X.shape} and {Y.shape}")
    if (dim is not None and X.shape[1] != dim) or (outputs is not None and Y.shape[1] != outputs):
        raise ValueError(f"X must have {dim} columns and Y {outputs}, got {X.shape} and {Y.shape}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError("X and Y must be finite")
    return X, Y
