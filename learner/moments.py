"""Exact moment matching (pure jax functions), as in the original PILCO code's gp0/gp1/gp2/gSat.

Everything here takes and returns jax arrays and is meant to be traced inside ``jax.jit``; the
classes in ``gp.py``, ``sparse.py`` and ``policies.py`` wrap it for numpy callers.

Notation (PILCO-CONVENTIONS.md): an input ``x ~ N(m, s)`` of dimension D, E outputs, ``log_hyp``
of shape (D+2, E) with rows log length-scales, log sf, log sn. A model for moment matching is
``MMArrays(centres, beta, iK, log_hyp[, mean_map, mean_offset[, mean_amp, mean_freq,
mean_phase]])``: for the full GP the
centres are the training inputs, ``beta = (K + sn^2 I)^-1 y`` and ``iK = (K + sn^2 I)^-1``;
for FITC the centres are the pseudo-inputs and ``beta``, ``iK`` the FITC equivalents (thesis
p. 40). Padding rows have ``beta = 0`` and zero rows/columns in ``iK``, so they add exact
zeros. A prior mean linear in the input, or linear plus sinusoids, adds its terms
(``_with_mean``).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.custom_derivatives import SymbolicZero
from jax.scipy.linalg import cho_solve
from jax.scipy.stats import norm

from . import _jax  # noqa: F401  (float64)
from .arrays import Array


class MMArrays(NamedTuple):
    """What moment matching needs of a (full or sparse) GP, and its prior mean: the GP models
    ``f(x) = mean_map @ x + mean_offset + mean_amp @ sin(mean_freq @ x + mean_phase) + g(x)``
    with ``g`` zero-mean (no rows in ``mean_map``: ``f = g``; none in ``mean_freq``: linear)."""

    centres: Array  # (n, D)
    beta: Array  # (n, E)
    iK: Array  # (E, n, n)
    log_hyp: Array  # (D+2, E)
    mean_map: Array = jnp.zeros((0, 0))  # (E, D), or (0, 0): no prior mean
    mean_offset: Array = jnp.zeros(0)  # (E,)
    mean_amp: Array = jnp.zeros((0, 0))  # (E, K)
    mean_freq: Array = jnp.zeros((0, 0))  # (K, D)
    mean_phase: Array = jnp.zeros(0)  # (K,)


def _sym(a: Array) -> Array:
    return (a + jnp.swapaxes(a, -1, -2)) / 2


def _given(t: object) -> bool:
    return not isinstance(t, SymbolicZero)


def _exp_matrix(qa: Array, qb: Array, Q: Array, Xa: Array, Xb: Array) -> Array:
    """``L_pij = exp(qa_pi + qb_pj + 2 Xa_pi Q_p Xb_pj^T)`` (the O(n^2) exponentials)."""
    return jnp.exp(qa[:, :, None] + qb[:, None, :] + 2.0 * ((Xa @ Q) @ jnp.swapaxes(Xb, 1, 2)))


def _with_ones(X: Array) -> Array:
    return jnp.concatenate([X, jnp.ones(X.shape[:2] + (1,))], -1)


@jax.custom_jvp
def _cross_sums(
    qa: Array, qb: Array, Q: Array, Xa: Array, Xb: Array, ba: Array, bb: Array
) -> Array:
    """``ba_p^T L_p bb_p`` per output pair p, with L from ``_exp_matrix``.

    The second moments' O(n^2) core for the pairs a != b (and every pair of gp2), whose weights
    ``ba bb^T`` are rank one: the value and every derivative are products of L with a few
    vectors, so no n x n weight matrix is read. The JVP rule forms L once and reduces it to
    those products in the same pass as the value; reverse mode then keeps only them (n x D per
    pair) as residuals and never recomputes or stores L.
    """
    return jnp.einsum("pi,pij,pj->p", ba, _exp_matrix(qa, qb, Q, Xa, Xb), bb)


@partial(_cross_sums.defjvp, symbolic_zeros=True)
def _cross_sums_jvp(primals: tuple[Array, ...], tangents: tuple[Array, ...]) -> tuple[Array, Array]:
    """With ``G = diag(ba) L diag(bb)``: d/dqa = G 1, d/dqb = G^T 1, d/dQ = 2 Xa^T G Xb,
    d/dXa = 2 G Xb Q^T, d/dXb = 2 G^T Xa Q, d/dba = L bb, d/dbb = L^T ba."""
    qa, qb, Q, Xa, Xb, ba, bb = primals
    dqa, dqb, dQ, dXa, dXb, dba, dbb = tangents
    L = _exp_matrix(qa, qb, Q, Xa, Xb)
    Lb = L @ (bb[..., None] * _with_ones(Xb))  # (P, n, D + 1): L (bb Xb) and L bb
    rows, GXb = ba * Lb[..., -1], ba[..., None] * Lb[..., :-1]
    XaQ = Xa @ Q if _given(dXb) else jnp.zeros(Xa.shape[:2] + (0,))
    La = jnp.einsum("pij,pid->pjd", L, ba[..., None] * _with_ones(XaQ))  # L^T ba [Xa Q, 1]
    cols = bb * La[..., -1]
    out = jnp.sum(rows, 1)
    tangent = jnp.zeros_like(out)
    if _given(dqa):
        tangent = tangent + jnp.sum(dqa * rows, 1)
    if _given(dqb):
        tangent = tangent + jnp.sum(dqb * cols, 1)
    if _given(dQ):
        tangent = tangent + 2.0 * jnp.sum(dQ * (jnp.swapaxes(Xa, 1, 2) @ GXb), (1, 2))
    if _given(dXa):
        tangent = tangent + 2.0 * jnp.sum(dXa * (GXb @ jnp.swapaxes(Q, 1, 2)), (1, 2))
    if _given(dXb):
        tangent = tangent + 2.0 * jnp.sum(dXb * bb[..., None] * La[..., :-1], (1, 2))
    if _given(dba):
        tangent = tangent + jnp.sum(dba * Lb[..., -1], 1)
    if _given(dbb):
        tangent = tangent + jnp.sum(dbb * La[..., -1], 1)
    return out, tangent


@jax.custom_jvp
def _symmetric_sums(q: Array, Q: Array, X: Array, b: Array, iK: Array) -> Array:
    """``sum_ij (b_i b_j - iK_ij) L_ij`` per output a, with ``L_ij = exp(q_i + q_j +
    2 X_i Q X_j^T)`` for a symmetric Q and iK: the pairs (a, a) of gp0, with the model
    variance's ``- tr(iK L)`` (PILCO-CONVENTIONS, E_x[sigma^2(x)]).

    ``G = W * L`` is symmetric, so its column sums are its row sums: one product
    ``G [X, 1]`` gives the value and every derivative but the weights' (which need L itself).
    """
    return jnp.sum((b[:, :, None] * b[:, None, :] - iK) * _exp_matrix(q, q, Q, X, X), (1, 2))


@partial(_symmetric_sums.defjvp, symbolic_zeros=True)
def _symmetric_sums_jvp(
    primals: tuple[Array, ...], tangents: tuple[Array, ...]
) -> tuple[Array, Array]:
    """d/dq = 2 G 1, d/dQ = 2 X^T G X, d/dX = 2 G X (Q + Q^T), d/db = 2 L b, d/diK = -L."""
    q, Q, X, b, iK = primals
    dq, dQ, dX, db, diK = tangents
    L = _exp_matrix(q, q, Q, X, X)
    GX1 = ((b[:, :, None] * b[:, None, :] - iK) * L) @ _with_ones(X)  # (E, n, D + 1)
    rows, GX = GX1[..., -1], GX1[..., :-1]
    out = jnp.sum(rows, 1)
    tangent = jnp.zeros_like(out)
    if _given(dq):
        tangent = tangent + 2.0 * jnp.sum(dq * rows, 1)
    if _given(dQ):
        tangent = tangent + 2.0 * jnp.sum(dQ * (jnp.swapaxes(X, 1, 2) @ GX), (1, 2))
    if _given(dX):
        tangent = tangent + 2.0 * jnp.sum(dX * (GX @ (Q + jnp.swapaxes(Q, 1, 2))), (1, 2))
    if _given(db):
        tangent = tangent + 2.0 * jnp.sum(db * jnp.einsum("pij,pj->pi", L, b), 1)
    if _given(diK):
        tangent = tangent - jnp.sum(diK * L, (1, 2))
    return out, tangent


@jax.custom_jvp
def _unit_shifted_inverse(w: Array, s: Array) -> tuple[Array, Array]:
    """Inverses and ``1 / sqrt(det)`` of ``A_k = diag(w_k) s diag(w_k) + I`` for each row w_k.

    gp0 needs these for every output (B, w = Lambda^-1/2) and output pair (Z, w = P^1/2). Their
    eigenvalues are >= 1, so the explicit inverse is as accurate as a solve; one batched
    Cholesky serves all of them, and the JVP rule (dA^-1 = -A^-1 dA A^-1, d log|A| =
    tr(A^-1 dA)) is made of products, where jax's own rules for a Cholesky solve add a
    triangular solve per derivative.
    """
    eye = jnp.eye(s.shape[-1])
    L = jnp.linalg.cholesky(w[:, :, None] * s * w[:, None, :] + eye)
    inv = _sym(cho_solve((L, True), jnp.broadcast_to(eye, L.shape)))
    return inv, 1.0 / jnp.prod(jnp.diagonal(L, axis1=-2, axis2=-1), -1)


@_unit_shifted_inverse.defjvp
def _unit_shifted_inverse_jvp(
    primals: tuple[Array, ...], tangents: tuple[Array, ...]
) -> tuple[tuple[Array, Array], tuple[Array, Array]]:
    (w, s), (dw, ds) = primals, tangents
    inv, rdet = _unit_shifted_inverse(w, s)
    dA = w[:, :, None] * ds * w[:, None, :]
    dA = dA + _sym(2.0 * dw[:, :, None] * s * w[:, None, :])
    return (inv, rdet), (-inv @ dA @ inv, -0.5 * rdet * jnp.sum(inv * dA, (-2, -1)))


def gp_moments(
    model: MMArrays, m: Array, s: Array, model_variance: bool = True
) -> tuple[Array, Array, Array]:
    """Mean M (E), covariance S (E, E) and cross-covariance C = cov[x, f] (D, E) at N(m, s).

    ``model_variance=True`` is gp0/gp1: S holds Var_x[mu(x)] + E_x[sigma^2(x)] on its diagonal
    (latent variance, no noise sn^2). ``False`` is gp2 (the RBF policy): the covariance of the
    GP mean function only. ``s`` may be zero or singular: nothing here inverts it; the cross
    covariance is ``s V`` with ``V_e = sum_i beta_ei q_ei (s + Lambda_e)^-1 (x_i - m)``.
    """
    X, beta, iK, lh = model.centres, model.beta, model.iK, model.log_hyp
    D = X.shape[1]
    iell = jnp.exp(-lh[:D]).T  # (E, D) inverse length-scales
    lsf2 = 2.0 * lh[D]  # (E,) log signal variance
    inp = X - m  # (n, D)

    # Mean and inv(s) * input-output covariance (gp0 step 2).
    scaled = inp[None] * iell[:, None, :]  # (E, n, D): Lambda^-1/2 (x_i - m)
    # B = Lambda^-1/2 s Lambda^-1/2 + I per output and, for the second moments below,
    # Z = P^1/2 s P^1/2 + I per output pair, in one batch.
    E = beta.shape[1]
    ia, ib = np.triu_indices(E)
    sqp = jnp.sqrt(iell[ia] ** 2 + iell[ib] ** 2)  # (P, D)
    inv, rdet = _unit_shifted_inverse(jnp.concatenate([iell, sqp]), s)
    t = scaled @ inv[:E]  # scaled B^-1
    lb = jnp.exp(-0.5 * jnp.sum(scaled * t, -1)) * beta.T  # (E, n): beta_i q_i / c
    c = jnp.exp(lsf2) * rdet[:E]  # sf^2 / sqrt|B|
    M = c * jnp.sum(lb, -1)
    V = jnp.einsum("end,en->de", t * iell[:, None, :], lb) * c  # (D, E)
    k = lsf2[:, None] - 0.5 * jnp.sum(scaled**2, -1)  # (E, n)

    # Second moments (gp0 step 3) for the output pairs a <= b only (S is symmetric):
    # R = s (Lambda_a^-1 + Lambda_b^-1) + I, written through the symmetric
    # Z = P^1/2 s P^1/2 + I with P = diag(Lambda_a^-1 + Lambda_b^-1): det R = det Z and
    # R^-1 s = s - s P^1/2 Z^-1 P^1/2 s, so no unsymmetric solve and no inverse of s.
    ii = inp[None] * iell[:, None, :] ** 2  # (E, n, D): Lambda^-1 (x_i - m)
    W = s * sqp[:, None, :]  # s P^1/2
    Q = _sym(s - W @ inv[E:] @ jnp.swapaxes(W, -1, -2)) / 2  # R^-1 s / 2
    t2 = rdet[E:]  # 1 / sqrt|R|, (P,)
    # The cross term 2 A_i Q B_j^T with A = Lambda_a^-1 (x_i - m), B = Lambda_b^-1 (x_j - m) is
    # split into 2 Xa_i Q Xb_j^T on inputs centred at a constant c (the centres' mean, so the
    # split loses no precision) plus terms linear in i or j, folded into qa and qb.
    A, Bm = ii[ia], ii[ib]  # (P, n, D)
    c = jax.lax.stop_gradient(jnp.mean(X, 0))  # any constant gives the same sum
    Xc = (X - c)[None] * iell[:, None, :] ** 2  # (E, n, D): Lambda^-1 (x_i - c)
    mc = (m - c)[None] * iell**2  # (E, D): Lambda^-1 (m - c)
    Xa, Xb, ma, mb = Xc[ia], Xc[ib], mc[ia], mc[ib]
    Qmb = jnp.einsum("pde,pe->pd", Q, mb)
    maQ = jnp.einsum("pd,pde->pe", ma, Q)
    const = 2.0 * jnp.sum(maQ * mb, -1)  # (P,)
    qa = k[ia] + jnp.sum((A @ Q) * A - 2.0 * Xa * Qmb[:, None], -1) + const[:, None]
    qb = k[ib] + jnp.sum((Bm @ Q) * Bm - 2.0 * Xb * maQ[:, None], -1)
    ba, bb = beta.T[ia], beta.T[ib]
    if not model_variance:  # gp2: the mean function only, rank-one weights for every pair
        pair = _cross_sums(qa, qb, Q, Xa, Xb, ba, bb) * t2
    else:  # gp0: the pairs (a, a) carry - tr(iK L) and are symmetric (there qa = qb + const)
        d, o = np.flatnonzero(ia == ib), np.flatnonzero(ia != ib)
        q = qb[d] + const[d, None] / 2  # split evenly: the exponent is that of qa_i + qb_j
        same = _symmetric_sums(q, Q[d], Xc, beta.T, iK) * t2[d]
        parts = [same + jnp.exp(lsf2)]
        if len(o):
            parts.append(_cross_sums(qa[o], qb[o], Q[o], Xa[o], Xb[o], ba[o], bb[o]) * t2[o])
        pair = jnp.concatenate(parts)[np.argsort(np.concatenate([d, o]))]  # (P,), pair order
    S = jnp.zeros((E, E)).at[ia, ib].set(pair).at[ib, ia].set(pair)
    S = _sym(S - jnp.outer(M, M))
    return _with_mean(model, m, s, M, S, s @ V)


def _with_mean(
    model: MMArrays, m: Array, s: Array, M: Array, S: Array, C: Array
) -> tuple[Array, Array, Array]:
    """The moments of ``f = h(x) + g(x)`` from those of ``g`` (M, S, C = cov[x, g]) and of the
    prior mean h (``_prior_moments``: E h, var h and G = E[dh/dx]): ``E f = E h + M``,
    ``cov[x, f] = s G^T + C`` and ``var f = var h + G C + C^T G^T + S``. The cross term
    ``cov[h, g] = G cov[x, g]`` is exact for a linear h, and for any h when x and g are jointly
    Gaussian (Stein's lemma), which moment matching assumes."""
    if not model.mean_map.shape[0]:  # static: no prior mean, nothing traced
        return M, S, C
    Eh, Vh, G = _prior_moments(model, m, s)
    GC = G @ C
    return Eh + M, _sym(Vh + GC + GC.T + S), s @ G.T + C


def _prior_moments(model: MMArrays, m: Array, s: Array) -> tuple[Array, Array, Array]:
    """E h, var h and E[dh/dx] of ``h(x) = W x + w + B sin(Omega x + phi)`` for x ~ N(m, s),
    exact (as the original code's gSin): with ``a = Omega m + phi`` and ``q = Omega s
    Omega^T``, ``E sin_k = exp(-q_kk/2) sin a_k``, ``cov[x, sin_k] = s omega_k exp(-q_kk/2)
    cos a_k`` and ``E sin_k sin_l = (exp(-(q_kk + q_ll - 2 q_kl)/2) cos(a_k - a_l)
    - exp(-(q_kk + q_ll + 2 q_kl)/2) cos(a_k + a_l)) / 2``."""
    W, w, B, Omega = model.mean_map, model.mean_offset, model.mean_amp, model.mean_freq
    Eh, Vh, G = W @ m + w, W @ s @ W.T, W
    if not Omega.shape[0]:  # static: linear
        return Eh, Vh, G
    a = Omega @ m + model.mean_phase
    sO = Omega @ s  # (K, D)
    q = sO @ Omega.T
    d = jnp.diag(q)
    e = jnp.exp(-d / 2)
    Es, Ec = e * jnp.sin(a), e * jnp.cos(a)
    minus = jnp.exp(-(d[:, None] + d[None, :] - 2 * q) / 2) * jnp.cos(a[:, None] - a[None, :])
    plus = jnp.exp(-(d[:, None] + d[None, :] + 2 * q) / 2) * jnp.cos(a[:, None] + a[None, :])
    Ssin = (minus - plus) / 2 - jnp.outer(Es, Es)
    X = (W @ sO.T) * Ec  # cov[W x, sin] (E, K)
    BX = B @ X.T
    return Eh + B @ Es, Vh + BX + BX.T + B @ Ssin @ B.T, W + (B * Ec) @ Omega


def sin_saturation(
    m: Array, s: Array, center: Array, halfrange: Array
) -> tuple[Array, Array, Array]:
    """Moments of ``u = center + halfrange * (9 sin v + sin 3v) / 8`` for ``v ~ N(m, s)``.

    The original code's gSat (through gSin on the augmented input [v; 3v] with weights
    [9e, e]/8). Returns M (U), S (U, U) and r (U) with ``cov[v, u] = s diag(r)``, so the
    covariance of anything jointly Gaussian with v and u is ``cov[., v] diag(r)``.
    """
    U = m.shape[0]
    P = jnp.concatenate([jnp.eye(U), 3.0 * jnp.eye(U)])
    ma = P @ m
    sa = P @ s @ P.T
    w = jnp.concatenate([9.0 * halfrange, halfrange]) / 8.0
    va = jnp.diagonal(sa)
    M2 = w * jnp.exp(-va / 2) * jnp.sin(ma)
    lq = -(va[:, None] + va[None, :]) / 2
    q = jnp.exp(lq)
    S2 = (jnp.exp(lq + sa) - q) * jnp.cos(ma[:, None] - ma[None, :]) - (
        jnp.exp(lq - sa) - q
    ) * jnp.cos(ma[:, None] + ma[None, :])
    S2 = jnp.outer(w, w) * S2 / 2
    cv = w * jnp.exp(-va / 2) * jnp.cos(ma)
    M = center + M2[:U] + M2[U:]
    S = S2[:U, :U] + S2[:U, U:] + S2[U:, :U] + S2[U:, U:]
    return M, _sym(S), cv[:U] + 3.0 * cv[U:]


def gaussian_bump_expectation(m: Array, s: Array, centre: Array, cov: Array) -> Array:
    """E[exp(-1/2 (x-c)^T cov^-1 (x-c))] for x ~ N(m, s), in closed form.

    ``= det(I + s W)^-1/2 exp(-1/2 (m-c)^T W (I + s W)^-1 (m-c))`` with ``W = cov^-1``, written as
    ``sqrt(|cov| / |cov + s|) exp(-1/2 (m-c)^T (cov + s)^-1 (m-c))`` (equal, and never inverts s).
    """
    Lc = jnp.linalg.cholesky(cov)
    Ls = jnp.linalg.cholesky(cov + s)
    d = m - centre
    z = cho_solve((Ls, True), d[:, None])[:, 0]
    logdet = jnp.sum(jnp.log(jnp.diagonal(Lc))) - jnp.sum(jnp.log(jnp.diagonal(Ls)))
    return jnp.exp(logdet - 0.5 * d @ z)


def clip_moments(m: Array, s: Array, a: Array) -> tuple[Array, Array, Array]:
    """Moments of ``c = clip(d, -a, a)`` (per coordinate) for ``d ~ N(m, s)``: what a driver
    that moves every servo at most ``a`` from its last command does with a wanted change d.

    Mean and variance of each coordinate are exact (the truncated normal with the tails at the
    bounds). ``r`` is ``P(|d_i| < a_i)``: by Stein's lemma ``cov[w, c_i] = cov[w, d_i] r_i``
    exactly for any w jointly Gaussian with d, so ``cov[., c] = cov[., d] diag(r)``. Between two
    coordinates the same linearisation gives ``cov[c_i, c_j] ~ r_i r_j s_ij``, an approximation
    (within 15% of the largest Monte Carlo covariance in ``tests/learner/test_step_limit.py``).
    """
    sd = jnp.sqrt(jnp.maximum(jnp.diagonal(s), 1e-30))
    lo, hi = (-a - m) / sd, (a - m) / sd
    Phi_lo, Phi_hi = norm.cdf(lo), norm.cdf(hi)
    phi_lo, phi_hi = norm.pdf(lo), norm.pdf(hi)
    r = Phi_hi - Phi_lo
    ez = phi_lo - phi_hi  # E[z 1{lo < z < hi}]
    ez2 = r + lo * phi_lo - hi * phi_hi  # E[z^2 1{lo < z < hi}]
    tails = 1 - r
    M = m * r + sd * ez + a * ((1 - Phi_hi) - Phi_lo)
    E2 = m**2 * r + 2 * m * sd * ez + sd**2 * ez2 + a**2 * tails
    var = jnp.maximum(E2 - M**2, 0.0)
    S = s * jnp.outer(r, r)
    S = S - jnp.diag(jnp.diagonal(S)) + jnp.diag(var)
    return M, _sym(S), r
