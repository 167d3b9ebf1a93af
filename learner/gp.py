"""Full GP dynamics model: independent SE-ARD GPs per output (the original code's gp0).

Hyperparameters are a (D+2, E) array of logs, one column per output: log length-scales, log
signal std, log noise std. Fitting maximises the log marginal likelihood (evidence) with exact
jax gradients and L-BFGS-B, starting from the original code's initialisation, with its "curb"
penalty (length-scales at most ~100 input stds, signal-to-noise at most ~500) and a hard noise
floor, so the noise cannot collapse when there are few points.

Data are padded to size buckets with masked points, so that every compiled function (evidence,
trajectory, policy gradient) sees one shape per bucket and results equal the unpadded ones.
"""

from __future__ import annotations

import functools
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import TypeAlias

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg as sla
import scipy.optimize as sopt

from . import _jax  # float64, and the compiler options of every jit
from .arrays import Array, ArrayLike
from .moments import MMArrays, gp_moments

ValueAndGrad: TypeAlias = Callable[[Array], tuple[Array, Array]]
BoxBounds: TypeAlias = Sequence[tuple[float | None, float | None]]

DEFAULT_BUCKET = 64
CURB_POWER = 30  # the original code's hypCurb: penalty (x / log(limit))^30, a soft wall


def bucket_size(n: int, bucket: int | None) -> int:
    """Smallest multiple of ``bucket`` holding ``n`` points (``n`` itself for no bucketing)."""
    if not bucket:
        return n
    return max(bucket, -(-n // bucket) * bucket)


def pad_rows(a: np.ndarray, size: int, fill_row: np.ndarray | None = None) -> np.ndarray:
    """``a`` padded to ``size`` rows with copies of ``fill_row`` (default zeros)."""
    extra = size - a.shape[0]
    if extra <= 0:
        return a
    row = np.zeros(a.shape[1:]) if fill_row is None else fill_row
    return np.concatenate([a, np.broadcast_to(row, (extra, *a.shape[1:]))])


def se_kernel(A: np.ndarray, B: np.ndarray, log_hyp_e: np.ndarray) -> np.ndarray:
    """``sf^2 exp(-1/2 sum_d (a_d - b_d)^2 / ell_d^2)`` for one output's log hyperparameters."""
    D = A.shape[1]
    ell = np.exp(log_hyp_e[:D])
    a, b = A / ell, B / ell
    d2 = np.sum(a**2, 1)[:, None] + np.sum(b**2, 1)[None, :] - 2 * a @ b.T
    return np.exp(2 * log_hyp_e[D] - np.maximum(d2, 0) / 2)


def cholesky_with_jitter(K: np.ndarray, max_tries: int = 6) -> np.ndarray:
    """Lower Cholesky factor; jitter (1e-10, 1e-9, ... times the mean diagonal) only on failure."""
    try:
        return np.linalg.cholesky(K)
    except np.linalg.LinAlgError:
        pass
    scale = np.mean(np.diag(K))
    for i in range(max_tries):
        try:
            return np.linalg.cholesky(K + 10.0 ** (i - 10) * scale * np.eye(len(K)))
        except np.linalg.LinAlgError:
            continue
    raise np.linalg.LinAlgError("kernel matrix is not positive definite even with jitter")


def initial_log_hyp(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """The original code's start: ell = std(inputs), sf = std(targets), sn = sf / 10."""
    E = Y.shape[1]
    lx = np.log(np.maximum(np.std(X, axis=0, ddof=1), 1e-6))
    ly = np.log(np.maximum(np.std(Y, axis=0, ddof=1), 1e-9))
    return np.vstack([np.repeat(lx[:, None], E, 1), ly[None], ly[None] - np.log(10.0)])


@dataclass(frozen=True)
class Curb:
    """The original code's hyperparameter curb (hypCurb): a steep penalty beyond the limits."""

    snr: float = 500.0  # signal-to-noise ratio sf / sn
    ls: float = 100.0  # length-scale in input standard deviations


DEFAULT_CURB = Curb()


def _curb_penalty(lh: Array, log_std_x: Array, curb: Curb) -> Array:
    D = log_std_x.shape[0]
    ls = jnp.sum(((lh[:D] - log_std_x[:, None]) / np.log(curb.ls)) ** CURB_POWER)
    snr = jnp.sum(((lh[D] - lh[D + 1]) / np.log(curb.snr)) ** CURB_POWER)
    return ls + snr


def _neg_log_evidence_one(lh_e: Array, X: Array, y: Array, mask: Array) -> Array:
    """-log p(y | X, theta) for one output, with masked (padding) points contributing nothing."""
    D = X.shape[1]
    Xs = X / jnp.exp(lh_e[:D])
    sq = jnp.sum((Xs[:, None, :] - Xs[None, :, :]) ** 2, -1)
    K = jnp.exp(2 * lh_e[D] - sq / 2) * (mask[:, None] * mask[None, :])
    K = K + jnp.diag(jnp.where(mask > 0, jnp.exp(2 * lh_e[D + 1]), 1.0))
    L = jnp.linalg.cholesky(K)
    ym = y * mask
    alpha = jax.scipy.linalg.cho_solve((L, True), ym)
    n = jnp.sum(mask)
    return 0.5 * ym @ alpha + jnp.sum(jnp.log(jnp.diagonal(L))) + 0.5 * n * np.log(2 * np.pi)


def neg_log_evidence(log_hyp: Array, X: Array, Y: Array, mask: Array) -> Array:
    """Sum over outputs of -log evidence; ``log_hyp`` (D+2, E), ``Y`` (n, E), ``mask`` (n,).

    One output at a time, not ``vmap``: jaxlib 0.10's batched LAPACK kernels (Cholesky,
    triangular solve) split their batch over XLA's CPU thread pool and block a pool thread until
    the pieces finish, so two of them running at once on a two-thread pool wait for each other
    for ever. An unbatched factorisation has no batch to split (``tests/learner/test_no_deadlock``).
    """
    terms = [_neg_log_evidence_one(log_hyp[:, e], X, Y[:, e], mask) for e in range(Y.shape[1])]
    return functools.reduce(operator.add, terms)  # as sum(), without its int 0


@partial(_jax.jit, static_argnames=("curb",))
def _fit_objective(
    flat: Array, X: Array, Y: Array, mask: Array, log_std_x: Array, curb: Curb
) -> tuple[Array, Array]:
    def f(flat: Array) -> Array:
        lh = flat.reshape(X.shape[1] + 2, Y.shape[1])
        return neg_log_evidence(lh, X, Y, mask) + _curb_penalty(lh, log_std_x, curb)

    return jax.value_and_grad(f)(flat)


def finite_or_penalty(value: ArrayLike, grad: ArrayLike) -> tuple[float, np.ndarray]:
    """(value, grad) as numpy, or (1e10, 0) where either is not finite, so that L-BFGS-B's
    line search backs off from a failed Cholesky instead of stopping on NaN."""
    v, g = float(value), np.asarray(grad, dtype=float)  # type: ignore[arg-type]
    if not np.isfinite(v) or not np.all(np.isfinite(g)):
        return 1e10, np.zeros_like(g)
    return v, g


def minimize_lbfgsb(
    fun_and_grad: ValueAndGrad,
    x0: np.ndarray,
    bounds: BoxBounds | None = None,
    maxiter: int = 300,
) -> sopt.OptimizeResult:
    """scipy L-BFGS-B on a jax (value, grad) function; non-finite values count as +1e10."""

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        return finite_or_penalty(*fun_and_grad(jnp.asarray(x)))

    return sopt.minimize(
        f, x0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": maxiter}
    )


def noise_floor_array(Y: np.ndarray, noise_floor: ArrayLike | None) -> np.ndarray:
    """Per-output lower bound on the noise std: given (scalar or per output), or 1e-3 std(y)."""
    E = Y.shape[1]
    if noise_floor is None:
        return np.maximum(1e-3 * np.std(Y, axis=0), 1e-9)
    return np.broadcast_to(np.asarray(noise_floor, dtype=float), (E,)).copy()


def fit_log_hyp(
    X: ArrayLike,
    Y: ArrayLike,
    *,
    init: ArrayLike | None = None,
    noise_floor: ArrayLike | None = None,
    curb: Curb = DEFAULT_CURB,
    maxiter: int = 300,
    bucket: int | None = DEFAULT_BUCKET,
) -> np.ndarray:
    """Evidence maximisation: L-BFGS-B from the original code's start, from a noise-dominated
    start and from ``init`` if given, keeping the result with the best penalised evidence."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    n, D = X.shape
    E = Y.shape[1]
    size = bucket_size(n, bucket)
    Xp, Yp = pad_rows(X, size, X[0]), pad_rows(Y, size)
    mask = pad_rows(np.ones(n), size)
    log_std_x = np.log(np.maximum(np.std(X, axis=0, ddof=1), 1e-6))
    floor = np.log(noise_floor_array(Y, noise_floor))
    bounds: list[tuple[float | None, float | None]] = [(None, None)] * ((D + 1) * E)
    bounds += [(float(f), None) for f in floor]

    def objective(flat: Array) -> tuple[Array, Array]:
        return _fit_objective(flat, Xp, Yp, mask, log_std_x, curb)

    # The original start (sn = sf / 10) can end in a short-length-scale optimum that fits the
    # noise; a noise-dominated start (sn = sf / 2) often finds a better one. The best wins.
    noisy = initial_log_hyp(X, Y)
    noisy[D + 1] = noisy[D] - np.log(2.0)
    starts = [initial_log_hyp(X, Y), noisy] + (
        [np.asarray(init, float)] if init is not None else []
    )
    best: np.ndarray | None = None
    best_f = np.inf
    for lh0 in starts:
        lh0 = lh0.copy()
        lh0[D + 1] = np.maximum(lh0[D + 1], floor + 1e-6)
        res = minimize_lbfgsb(objective, lh0.ravel(), bounds=bounds, maxiter=maxiter)
        if res.fun < best_f:
            best, best_f = res.x, res.fun
    if best is None:
        raise RuntimeError("GP evidence maximisation failed from every start")
    return best.reshape(D + 2, E)


@_jax.jit
def _moments_jit(model: MMArrays, m: Array, s: Array) -> tuple[Array, Array, Array]:
    return gp_moments(model, m, s, True)


#: A fixed prior mean, linear ``(W, w)`` or linear plus sinusoids ``(W, w, B, Omega, phi)``:
#: ``f(x) = W x + w + B sin(Omega x + phi) + g(x)``; W (E, D), w (E,), B (E, K), Omega (K, D),
#: phi (K,). Its moments at a Gaussian input are ``moments._with_mean``'s.
Mean: TypeAlias = tuple[np.ndarray, ...]


def prior_mean(mean: Mean, X: ArrayLike) -> np.ndarray:
    """The prior ``mean`` at inputs X (n, D): (n, E)."""
    X = np.atleast_2d(np.asarray(X, float))
    W, w, *sines = (np.asarray(a, float) for a in mean)
    out = X @ W.T + w
    if sines:
        B, Omega, phi = sines
        out = out + np.sin(X @ Omega.T + phi) @ B.T
    return out


def residuals(X: ArrayLike, Y: ArrayLike, mean: Mean | None) -> np.ndarray:
    """The targets less the prior mean at the inputs: what the zero-mean part models."""
    Y = np.asarray(Y, float)
    return Y if mean is None else Y - prior_mean(mean, X)


class GP:
    """Independent SE-ARD GPs per output, with moment matching at Gaussian inputs.

    ``Y`` are the targets of the zero-mean part; with a prior ``mean`` (``Mean``) the model is
    ``f(x) = h(x) + g(x)``, so ``Y`` are the data's targets less ``h(x)`` (``residuals``), and
    predictions and moments add the mean back."""

    def __init__(
        self,
        X: ArrayLike,
        Y: ArrayLike,
        log_hyp: ArrayLike,
        *,
        bucket: int | None = DEFAULT_BUCKET,
        mean: Mean | None = None,
    ):
        self.mean = None if mean is None else tuple(np.asarray(a, float) for a in mean)
        self.X = np.atleast_2d(np.asarray(X, dtype=float))
        self.Y = np.asarray(Y, dtype=float).reshape(len(self.X), -1)
        self.log_hyp = np.asarray(log_hyp, dtype=float)
        n, D = self.X.shape
        E = self.Y.shape[1]
        if self.log_hyp.shape != (D + 2, E):
            raise ValueError(f"log_hyp must have shape {(D + 2, E)}, got {self.log_hyp.shape}")
        self.bucket = bucket
        self._mm: MMArrays | None = None
        self._factorise()

    # -- construction ------------------------------------------------------------------------
    def _factorise(self) -> None:
        n, D = self.X.shape
        E = self.Y.shape[1]
        self.beta = np.zeros((n, E))
        self.iK = np.zeros((E, n, n))
        for e in range(E):
            K = se_kernel(self.X, self.X, self.log_hyp[:, e])
            K[np.diag_indices(n)] += np.exp(2 * self.log_hyp[D + 1, e])
            L = cholesky_with_jitter(K)
            self.iK[e] = sla.cho_solve((L, True), np.eye(n))
            self.beta[:, e] = sla.cho_solve((L, True), self.Y[:, e])

    @classmethod
    def fit(
        cls,
        X: ArrayLike,
        Y: ArrayLike,
        *,
        init: ArrayLike | None = None,
        noise_floor: ArrayLike | None = None,
        curb: Curb = DEFAULT_CURB,
        maxiter: int = 300,
        bucket: int | None = DEFAULT_BUCKET,
        mean: Mean | None = None,
    ) -> GP:
        """Fit the hyperparameters by evidence maximisation and return the trained GP (on the
        data's targets ``Y`` less the prior ``mean``, if given)."""
        R = residuals(X, Y, mean)
        lh = fit_log_hyp(
            X, R, init=init, noise_floor=noise_floor, curb=curb, maxiter=maxiter, bucket=bucket
        )
        return cls(X, R, lh, bucket=bucket, mean=mean)

    # -- properties --------------------------------------------------------------------------
    @property
    def input_dim(self) -> int:
        return self.X.shape[1]

    @property
    def output_dim(self) -> int:
        return self.Y.shape[1]

    @property
    def noise_std(self) -> np.ndarray:
        """Inferred noise std per output (sn)."""
        return np.exp(self.log_hyp[self.input_dim + 1])

    @property
    def signal_std(self) -> np.ndarray:
        return np.exp(self.log_hyp[self.input_dim])

    @property
    def snr(self) -> np.ndarray:
        """Signal-to-noise ratio sf / sn per output (the paper reports 2-6 for the arm)."""
        return self.signal_std / self.noise_std

    def log_evidence(self) -> float:
        """log p(Y | X, log_hyp), summed over outputs."""
        mask = np.ones(len(self.X))
        return -float(neg_log_evidence(*map(jnp.asarray, (self.log_hyp, self.X, self.Y, mask))))

    # -- prediction --------------------------------------------------------------------------
    def predict(self, Xs: ArrayLike, include_noise: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Point predictions at test inputs ``Xs`` (m, D): mean (m, E) and variance (m, E)."""
        Xs = np.atleast_2d(np.asarray(Xs, dtype=float))
        centres, beta, iK = self._centres_beta_iK()
        D, E = self.input_dim, self.output_dim
        mean = np.empty((len(Xs), E))
        var = np.empty((len(Xs), E))
        for e in range(E):
            k = se_kernel(Xs, centres, self.log_hyp[:, e])
            mean[:, e] = k @ beta[:, e]
            var[:, e] = np.exp(2 * self.log_hyp[D, e]) - np.einsum("ij,jk,ik->i", k, iK[e], k)
            if include_noise:
                var[:, e] += np.exp(2 * self.log_hyp[D + 1, e])
        if self.mean is not None:
            mean += prior_mean(self.mean, Xs)
        return mean, np.maximum(var, 0.0)

    def _centres_beta_iK(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.X, self.beta, self.iK

    def _moment_bucket(self) -> int | None:
        return self.bucket

    def mm_arrays(self) -> MMArrays:
        """Arrays for moment matching, padded to the bucket size with exact-zero rows."""
        if self._mm is None:
            self._mm = self._padded_mm_arrays()
        return self._mm

    def _padded_mm_arrays(self) -> MMArrays:
        centres, beta, iK = self._centres_beta_iK()
        n = len(centres)
        size = bucket_size(n, self._moment_bucket())
        iKp = np.zeros((iK.shape[0], size, size))
        iKp[:, :n, :n] = iK
        prior = () if self.mean is None else tuple(map(jnp.asarray, self.mean))
        return MMArrays(
            jnp.asarray(pad_rows(centres, size, centres[0])),
            jnp.asarray(pad_rows(beta, size)),
            jnp.asarray(iKp),
            jnp.asarray(self.log_hyp),
            *prior,
        )

    def moments(self, m: ArrayLike, s: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Moment matching at x ~ N(m, s): mean M (E), covariance S (E, E), C = cov[x, f] (D, E).

        S is the latent covariance (no noise sn^2); s may be zero or singular.
        """
        m = np.asarray(m, dtype=float).reshape(-1)
        s = np.asarray(s, dtype=float).reshape(len(m), len(m))
        M, S, C = _moments_jit(self.mm_arrays(), m, s)
        return np.asarray(M), np.asarray(S), np.asarray(C)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(n={len(self.X)}, D={self.input_dim}, "
            f"E={self.output_dim}, noise_std={np.round(self.noise_std, 5).tolist()})"
        )
