"""A plain-numpy transcription of the original PILCO code's forward pass (gp0.m, gSin/gSat.m,
conlin.m with conCat.m, propagate.m and a saturating loss), loop for loop.

It is not used for learning: it is the yardstick of ``pilco-lab bench learner`` (the jax J plus
its gradient should cost less than this forward pass alone) and a second, independently written
implementation for the tests. It follows the MATLAB code literally (``R \\ s``, ``det``), where
``moments.py`` uses equivalent symmetric forms.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np

Moments: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray]
# (X, beta, iK, hyp): training inputs, gp0_factor's beta and iK, log hyper-parameters
FactoredGP: TypeAlias = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def _maha(a: np.ndarray, b: np.ndarray, Q: np.ndarray) -> np.ndarray:
    return np.sum((a @ Q) * a, 1)[:, None] + np.sum((b @ Q) * b, 1)[None, :] - 2 * a @ Q @ b.T


def gp0(X: np.ndarray, Y: np.ndarray, hyp: np.ndarray, m: np.ndarray, s: np.ndarray) -> Moments:
    """gp0.m: M (E), S (E, E) and V = inv(s) cov[x, f] (D, E), for training data X, Y."""
    return gp_moments_from(X, *gp0_factor(X, Y, hyp), hyp, m, s)


def gp0_factor(X: np.ndarray, Y: np.ndarray, hyp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """gp0.m step 1 (cached there between calls): beta (n, E) and iK (E, n, n)."""
    n, D = X.shape
    E = Y.shape[1]
    iK = np.zeros((E, n, n))
    beta = np.zeros((n, E))
    for i in range(E):
        inp = X / np.exp(hyp[:D, i])
        K = np.exp(2 * hyp[D, i] - _maha(inp, inp, np.eye(D)) / 2)
        L = np.linalg.cholesky(K + np.exp(2 * hyp[D + 1, i]) * np.eye(n))
        iK[i] = np.linalg.solve(L.T, np.linalg.solve(L, np.eye(n)))
        beta[:, i] = np.linalg.solve(L.T, np.linalg.solve(L, Y[:, i]))
    return beta, iK


def gp_moments_from(
    centres: np.ndarray,
    beta: np.ndarray,
    iK: np.ndarray,
    hyp: np.ndarray,
    m: np.ndarray,
    s: np.ndarray,
) -> Moments:
    """Steps 2-4 of gp0.m (and gp1.m with pseudo-inputs as centres)."""
    n, D = centres.shape
    E = beta.shape[1]
    k = np.zeros((n, E))
    M = np.zeros(E)
    V = np.zeros((D, E))
    S = np.zeros((E, E))
    inp = centres - m
    for i in range(E):
        iL = np.diag(np.exp(-hyp[:D, i]))
        inn = inp @ iL
        B = iL @ s @ iL + np.eye(D)
        t = np.linalg.solve(B.T, inn.T).T  # in / B
        lb = np.exp(-np.sum(inn * t, 1) / 2) * beta[:, i]
        tL = t @ iL
        c = np.exp(2 * hyp[D, i]) / np.sqrt(np.linalg.det(B))
        M[i] = np.sum(lb) * c
        V[:, i] = tL.T @ lb * c
        k[:, i] = 2 * hyp[D, i] - np.sum(inn * inn, 1) / 2
    for i in range(E):
        ii = inp / np.exp(2 * hyp[:D, i])
        for j in range(i + 1):
            R = s @ np.diag(np.exp(-2 * hyp[:D, i]) + np.exp(-2 * hyp[:D, j])) + np.eye(D)
            t = 1 / np.sqrt(np.linalg.det(R))
            ij = inp / np.exp(2 * hyp[:D, j])
            L = np.exp(
                k[:, i][:, None] + k[:, j][None, :] + _maha(ii, -ij, np.linalg.solve(R, s) / 2)
            )
            if i == j:
                S[i, i] = t * (beta[:, i] @ L @ beta[:, i] - np.sum(iK[i] * L))
            else:
                S[i, j] = S[j, i] = beta[:, i] @ L @ beta[:, j] * t
        S[i, i] += np.exp(2 * hyp[D, i])
    return M, S - np.outer(M, M), V


def gsat(m: np.ndarray, v: np.ndarray, max_u: np.ndarray) -> Moments:
    """gSat.m on a control-only Gaussian: M, S and inv(v) cov[v, u] (U, U)."""
    d = len(m)
    P = np.vstack([np.eye(d), 3 * np.eye(d)])
    ma, va = P @ m, P @ v @ P.T
    e = np.concatenate([9 * max_u, max_u]) / 8
    vii = np.diag(va)
    M2 = e * np.exp(-vii / 2) * np.sin(ma)
    lq = -(vii[:, None] + vii[None, :]) / 2
    q = np.exp(lq)
    S2 = (np.exp(lq + va) - q) * np.cos(ma[:, None] - ma[None, :]) - (np.exp(lq - va) - q) * np.cos(
        ma[:, None] + ma[None, :]
    )
    S2 = np.outer(e, e) * S2 / 2
    C2 = np.diag(e * np.exp(-vii / 2) * np.cos(ma))
    Pc, Q = np.hstack([np.eye(d), np.eye(d)]), np.hstack([np.eye(d), 3 * np.eye(d)])
    return Pc @ M2, Pc @ S2 @ Pc.T, Q @ C2 @ Pc.T


def conlin_gsat(
    A: np.ndarray, b: np.ndarray, max_u: np.ndarray, m: np.ndarray, s: np.ndarray
) -> Moments:
    """conCat(@conlin, @gSat): M, S and inv(s) cov[x, u] (D, U)."""
    Mv, Sv, Vv = A @ m + b, A @ s @ A.T, A.T
    M, S, R = gsat(Mv, Sv, max_u)
    return M, (S + S.T) / 2, Vv @ R


def loss_sat_mixture(
    target: np.ndarray,
    widths: np.ndarray,
    obstacles: list[tuple[np.ndarray, np.ndarray, float]],
    m: np.ndarray,
    s: np.ndarray,
) -> float:
    """1 - mean_k E[exp(-|x-z|^2 / 2 sigma_k^2)] + sum_j nu_j E[obstacle bump] (lossSat.m form)."""
    D = len(m)
    L = 1.0
    for w in widths:
        W = np.eye(D) / w**2
        SW = s @ W
        iSpW = W @ np.linalg.inv(np.eye(D) + SW)
        L -= (
            np.exp(-(m - target) @ iSpW @ (m - target) / 2)
            / np.sqrt(np.linalg.det(np.eye(D) + SW))
            / len(widths)
        )
    for c, Sigma, nu in obstacles:
        W = np.linalg.inv(Sigma)
        SW = s @ W
        iSpW = W @ np.linalg.inv(np.eye(D) + SW)
        L += nu * np.exp(-(m - c) @ iSpW @ (m - c) / 2) / np.sqrt(np.linalg.det(np.eye(D) + SW))
    return L


def propagate(
    gp: FactoredGP,
    A: np.ndarray,
    b: np.ndarray,
    max_u: np.ndarray,
    m: np.ndarray,
    s: np.ndarray,
    u_center: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """propagate.m without angles: p(x_{t-1}) -> p(x_t) for a linear sine-saturated policy;
    ``gp = (X, beta, iK, hyp)`` with beta and iK from ``gp0_factor``."""
    D = len(m)
    Mu, Su, Vu = conlin_gsat(A, b, max_u, m, s)
    Mu = Mu + u_center
    q = s @ Vu
    mj = np.concatenate([m, Mu])
    Sj = np.block([[s, q], [q.T, Su]])
    Mf, Sf, Vf = gp_moments_from(*gp, mj, Sj)
    Cxf = (Sj @ Vf)[:D]
    Sn = s + Sf + Cxf + Cxf.T
    return m + Mf, (Sn + Sn.T) / 2


def expected_return(
    gp: FactoredGP,
    A: np.ndarray,
    b: np.ndarray,
    max_u: np.ndarray,
    target: np.ndarray,
    widths: np.ndarray,
    obstacles: list[tuple[np.ndarray, np.ndarray, float]],
    m0: np.ndarray,
    S0: np.ndarray,
    horizon: int,
    u_center: float | np.ndarray = 0.0,
) -> float:
    """J = sum_{t=1..T} E[c(x_t)] for ``u = u_center + max_u sat(A x + b)``, with
    ``gp = (centres, beta, iK, hyp)`` (``gp0_factor`` for a full GP)."""
    m, s, J = m0, S0, 0.0
    for _ in range(horizon):
        m, s = propagate(gp, A, b, max_u, m, s, u_center)
        J += loss_sat_mixture(target, widths, obstacles, m, s)
    return J
