"""Random models and Gaussians for the learner tests (fixed seeds by the callers)."""

import numpy as np

# An output map (Policy.output_map) of three outputs onto four controls, the fourth following
# the second and third as the rig's level wrist does: u3 = 4.5 - u1 - u2.
PLANE_MAP = (np.vstack([np.eye(3), [0.0, -1.0, -1.0]]), np.array([0.0, 0.0, 0.0, 4.5]))


def random_cov(rng, D, rank=None, scale=0.3):
    """A random PSD matrix with the given rank (full by default; 0 gives zeros), and a factor F
    with cov = F F^T for sampling."""
    rank = D if rank is None else rank
    F = scale * rng.standard_normal((D, rank))
    return F @ F.T, F


def sample(rng, m, F, n):
    return m + rng.standard_normal((n, F.shape[1])) @ F.T


def random_gp_data(rng, n, D, E, noise=0.05):
    X = rng.standard_normal((n, D))
    W = rng.standard_normal((D, E))
    Y = np.sin(X @ W / np.sqrt(D)) + noise * rng.standard_normal((n, E))
    return X, Y


def random_log_hyp(rng, D, E):
    return np.vstack(
        [
            np.log(1.2) + 0.3 * rng.standard_normal((D, E)),
            np.log(0.8) + 0.1 * rng.standard_normal((1, E)),
            np.log(0.05) + 0.1 * rng.standard_normal((1, E)),
        ]
    )


def mc_gp_moments(gp, m, F, rng, n=200_000):
    """Monte Carlo moments of the latent f(x), x ~ N(m, F F^T): mean, cov (including the
    posterior variance), cov[x, f]."""
    xs = sample(rng, m, F, n)
    mu, var = gp.predict(xs)
    M = mu.mean(0)
    S = np.cov(mu.T, bias=True).reshape(len(M), len(M)) + np.diag(var.mean(0))
    C = (xs - xs.mean(0)).T @ (mu - M) / n
    return M, S, C


def assert_moments_close(exact, mc, s, rel=0.01):
    """Closed-form (M, S, C) against Monte Carlo, to ``rel`` of the output's std (and of the
    input's std for the cross-covariance)."""
    (M, S, C), (Mmc, Smc, Cmc) = exact, mc
    scale = np.sqrt(np.max(np.diag(Smc)))
    np.testing.assert_allclose(M, Mmc, atol=rel * scale)
    np.testing.assert_allclose(S, Smc, atol=rel * scale**2)
    np.testing.assert_allclose(C, Cmc, atol=rel * scale * max(np.sqrt(np.max(np.diag(s))), 1e-3))
