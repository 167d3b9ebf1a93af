"""FITC sparse GP with pseudo-inputs (the original code's gp1), for large data sets.

Training covariance ``Q_nn + Lambda`` with ``Q_nn = K_nm Kmm^-1 K_mn``,
``Lambda = diag(K_nn - Q_nn) + sn^2 I`` and a ridge of 1e-6 on ``Kmm``. Moment matching uses the
same closed forms as the full GP with the pseudo-inputs as centres,
``beta = B^-1 K_mn Lambda^-1 y`` and ``Kmm^-1 - B^-1`` in place of ``(K + sn^2 I)^-1``, where
``B = Kmm + K_mn Lambda^-1 K_nm`` (Deisenroth's thesis, p. 40). The pseudo-inputs are shared by
all outputs, initialised from a random subset of the training inputs and optimised with the
hyperparameters on the FITC evidence.
"""

from __future__ import annotations

import functools
import operator
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg as sla

from . import _jax  # float64, and the compiler options of every jit
from .arrays import Array, ArrayLike
from .gp import (
    DEFAULT_BUCKET,
    DEFAULT_CURB,
    GP,
    Curb,
    Mean,
    _curb_penalty,
    bucket_size,
    cholesky_with_jitter,
    fit_log_hyp,
    minimize_lbfgsb,
    noise_floor_array,
    pad_rows,
    residuals,
    se_kernel,
)

RIDGE = 1e-6


def _se(A: Array, B: Array, lh_e: Array) -> Array:
    D = A.shape[1]
    a, b = A / jnp.exp(lh_e[:D]), B / jnp.exp(lh_e[:D])
    sq = jnp.sum((a[:, None, :] - b[None, :, :]) ** 2, -1)
    return jnp.exp(2 * lh_e[D] - sq / 2)


def _fitc_nle_one(lh_e: Array, Zu: Array, X: Array, y: Array, mask: Array) -> Array:
    """-log FITC evidence of one output; masked points have Lambda = 1 and zero K_mn columns."""
    D = X.shape[1]
    m = Zu.shape[0]
    Lm = jnp.linalg.cholesky(_se(Zu, Zu, lh_e) + RIDGE * jnp.eye(m))
    Vm = jax.scipy.linalg.solve_triangular(Lm, _se(Zu, X, lh_e) * mask[None, :], lower=True)
    lam = jnp.where(
        mask > 0, jnp.exp(2 * lh_e[D]) - jnp.sum(Vm**2, 0) + jnp.exp(2 * lh_e[D + 1]), 1.0
    )
    Vl = Vm / jnp.sqrt(lam)
    La = jnp.linalg.cholesky(jnp.eye(m) + Vl @ Vl.T)
    ys = y * mask / jnp.sqrt(lam)
    c = jax.scipy.linalg.solve_triangular(La, Vl @ ys, lower=True)
    logdet = 2 * jnp.sum(jnp.log(jnp.diagonal(La))) + jnp.sum(jnp.log(lam))
    n = jnp.sum(mask)
    return 0.5 * (ys @ ys - c @ c) + 0.5 * logdet + 0.5 * n * np.log(2 * np.pi)


def fitc_neg_log_evidence(
    log_hyp: Array, inducing: Array, X: Array, Y: Array, mask: Array
) -> Array:
    """Sum over outputs of -log FITC evidence (pseudo-inputs shared by the outputs).

    One output at a time, not ``vmap``, for the reason in ``gp.neg_log_evidence``: with m = 200
    pseudo-inputs the batched triangular solves deadlocked every unpinned two-core fit.
    """
    terms = [_fitc_nle_one(log_hyp[:, e], inducing, X, Y[:, e], mask) for e in range(Y.shape[1])]
    return functools.reduce(operator.add, terms)  # as sum(), without its int 0


@partial(_jax.jit, static_argnames=("curb", "m"))
def _fitc_objective(
    flat: Array, X: Array, Y: Array, mask: Array, log_std_x: Array, curb: Curb, m: int
) -> tuple[Array, Array]:
    D, E = X.shape[1], Y.shape[1]

    def f(flat: Array) -> Array:
        lh = flat[: (D + 2) * E].reshape(D + 2, E)
        Zu = flat[(D + 2) * E :].reshape(m, D)
        return fitc_neg_log_evidence(lh, Zu, X, Y, mask) + _curb_penalty(lh, log_std_x, curb)

    return jax.value_and_grad(f)(flat)


class SparseGP(GP):
    """FITC sparse GP; the same ``moments``, ``predict``, ``noise_std`` and ``snr`` as ``GP``."""

    def __init__(
        self,
        X: ArrayLike,
        Y: ArrayLike,
        log_hyp: ArrayLike,
        inducing: ArrayLike,
        *,
        bucket: int | None = DEFAULT_BUCKET,
        mean: Mean | None = None,
    ):
        self.inducing = np.atleast_2d(np.asarray(inducing, dtype=float))
        super().__init__(X, Y, log_hyp, bucket=bucket, mean=mean)
        if self.inducing.shape[1] != self.input_dim:
            raise ValueError("inducing inputs must have the training inputs' dimension")

    def _factorise(self) -> None:
        """beta and Kmm^-1 - B^-1 per output (gp1's cached variables)."""
        n, D = self.X.shape
        E = self.Y.shape[1]
        Zu = self.inducing
        m = len(Zu)
        self.beta = np.zeros((m, E))
        self.iK = np.zeros((E, m, m))
        for e in range(E):
            lh = self.log_hyp[:, e]
            Kmm = se_kernel(Zu, Zu, lh) + RIDGE * np.eye(m)
            Kmn = se_kernel(Zu, self.X, lh)
            Lm = cholesky_with_jitter(Kmm)
            Vm = sla.solve_triangular(Lm, Kmn, lower=True)
            lam = np.exp(2 * lh[D]) - np.sum(Vm**2, 0) + np.exp(2 * lh[D + 1])
            B = Kmm + (Kmn / lam) @ Kmn.T
            LB = cholesky_with_jitter(B)
            self.beta[:, e] = sla.cho_solve((LB, True), Kmn @ (self.Y[:, e] / lam))
            self.iK[e] = sla.cho_solve((Lm, True), np.eye(m)) - sla.cho_solve((LB, True), np.eye(m))

    def _centres_beta_iK(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.inducing, self.beta, self.iK

    def _moment_bucket(self) -> None:
        return None  # the pseudo-inputs have a fixed count: one compiled shape already

    def log_evidence(self) -> float:
        """log of the FITC evidence, summed over outputs."""
        mask = np.ones(len(self.X))
        return -float(
            fitc_neg_log_evidence(
                *map(jnp.asarray, (self.log_hyp, self.inducing, self.X, self.Y, mask))
            )
        )

    @classmethod
    def fit(
        cls,
        X: ArrayLike,
        Y: ArrayLike,
        *,
        n_inducing: int = 200,
        init: ArrayLike | None = None,
        inducing: ArrayLike | None = None,
        noise_floor: ArrayLike | None = None,
        curb: Curb = DEFAULT_CURB,
        maxiter: int = 300,
        seed: int = 0,
        bucket: int | None = DEFAULT_BUCKET,
        mean: Mean | None = None,
    ) -> SparseGP:
        """Hyperparameters from a full GP on a random subset (unless ``init`` is given), then
        hyperparameters and pseudo-inputs together on the FITC evidence (as the original
        code's train.m), on the targets less the prior ``mean``, if given."""
        X, Y = np.asarray(X, float), residuals(X, Y, mean)
        n, D = X.shape
        E = Y.shape[1]
        rng = np.random.default_rng(seed)
        if inducing is None:
            inducing = X[rng.choice(n, size=min(n_inducing, n), replace=False)]
        Zu = np.asarray(inducing, float)
        m = len(Zu)
        if init is None:
            subset = rng.choice(n, size=min(n, max(m, 2 * D)), replace=False)
            init = fit_log_hyp(
                X[subset],
                Y[subset],
                noise_floor=noise_floor_array(Y, noise_floor),
                curb=curb,
                maxiter=maxiter,
                bucket=bucket,
            )
        size = bucket_size(n, bucket)
        Xp, Yp, mask = pad_rows(X, size, X[0]), pad_rows(Y, size), pad_rows(np.ones(n), size)
        log_std_x = np.log(np.maximum(np.std(X, axis=0, ddof=1), 1e-6))
        floor = np.log(noise_floor_array(Y, noise_floor))
        lh0 = np.asarray(init, float).copy()
        lh0[D + 1] = np.maximum(lh0[D + 1], floor + 1e-6)
        bounds: list[tuple[float | None, float | None]] = [(None, None)] * ((D + 1) * E)
        bounds += [(float(f), None) for f in floor] + [(None, None)] * (m * D)

        def objective(flat: Array) -> tuple[Array, Array]:
            return _fitc_objective(flat, Xp, Yp, mask, log_std_x, curb, m)

        res = minimize_lbfgsb(
            objective,
            np.concatenate([lh0.ravel(), Zu.ravel()]),
            bounds=bounds,
            maxiter=maxiter,
        )
        lh = res.x[: (D + 2) * E].reshape(D + 2, E)
        return cls(X, Y, lh, res.x[(D + 2) * E :].reshape(m, D), bucket=bucket, mean=mean)


def fit_dynamics(
    X: ArrayLike,
    Y: ArrayLike,
    *,
    sparse_threshold: int = 400,
    n_inducing: int = 200,
    init: ArrayLike | None = None,
    noise_floor: ArrayLike | None = None,
    maxiter: int = 300,
    seed: int = 0,
    bucket: int | None = DEFAULT_BUCKET,
    mean: Mean | None = None,
) -> GP:
    """A full GP below ``sparse_threshold`` training points, FITC from there on (the paper:
    sparse for n >= 400); ``mean``: a fixed linear prior mean (``gp.GP``)."""
    if np.shape(X)[0] >= sparse_threshold:
        return SparseGP.fit(
            X,
            Y,
            n_inducing=n_inducing,
            init=init,
            noise_floor=noise_floor,
            maxiter=maxiter,
            seed=seed,
            bucket=bucket,
            mean=mean,
        )
    return GP.fit(
        X, Y, init=init, noise_floor=noise_floor, maxiter=maxiter, bucket=bucket, mean=mean
    )
