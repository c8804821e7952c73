"""Honest uncertainty where the Laplace approximation fails: posterior moments by
adaptive importance sampling.

Far from the jammer the likelihood of the jamming model is far from Gaussian in
(x, y, s): a curved ridge along which a stronger jammer farther away explains the data
as well as a weaker one nearer, and the bearing is poorly pinned. The inverse Fisher
information at the best fit then states a region that holds the truth 60-75% of the
time instead of 90%. Sampling the posterior around the fit (a multivariate Student-t
proposal from the Laplace covariance, widened; then a second round from the first
round's moments) gives its mean and covariance, which follow the ridge.

Everything is batched over samples; ``log_posterior`` costs one evaluation of the model
per sample and measurement (no Jacobian).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from models.world.jamming import P_EPS
from models.estimator.likelihood import LN_P_MAX, LN_P_MIN, S_MAX, S_MIN, Prior

# Student-t degrees of freedom of the proposal (heavy tails catch a long ridge).
PROPOSAL_DF = 4.0
# The first proposal's scale is the Laplace covariance times this.
FIRST_INFLATION = 16.0
# Later proposals: the previous round's covariance times this.
NEXT_INFLATION = 1.5


def model_p_only(theta: NDArray, pos: NDArray, k: float) -> NDArray:
    """Model P (S, M) of S parameter sets ``theta`` (S, J, 3) at positions ``pos`` (1 or S, M, 2)."""
    if theta.shape[1] == 1:  # the common case
        return _p_of(theta[:, 0], pos, k)
    # several jammers: P = 1 - prod_j (1 - P_j), one (S, M) jammer at a time (the (S, M, J, 2)
    # temporaries of a broadcast cost twice as much)
    miss = np.ones(np.broadcast_shapes(pos.shape[:-1], (theta.shape[0], 1)))
    for j in range(theta.shape[1]):
        miss *= 1.0 - _p_of(theta[:, j], pos, k)
    return np.clip(1.0 - miss, P_EPS, 1.0 - P_EPS)


def _p_of(theta: NDArray, pos: NDArray, k: float) -> NDArray:
    """P (S, M) of one jammer per parameter set (``theta`` (S, 3)), clipped to [P_EPS, 1 - P_EPS]."""
    dx = pos[..., 0] - theta[:, 0:1]
    dy = pos[..., 1] - theta[:, 1:2]
    beta = np.exp(np.clip(theta[:, 2:3], S_MIN, S_MAX))
    return np.clip(k * np.exp(-beta * np.sqrt(dx * dx + dy * dy)), P_EPS, 1.0 - P_EPS)


def log_p_one(theta: NDArray, pos: NDArray, k: float) -> NDArray:
    """ln P (S, M) of one jammer per parameter set (``theta`` (S, 1, 3), ``k`` > 0) at positions
    ``pos`` (1 or S, M, 2): ``ln k - beta r`` clipped as ``model_p_only`` clips P, without its
    exp and log (the tracker's importance sampling spends most of its time here)."""
    dx = pos[..., 0] - theta[:, 0, 0:1]
    dy = pos[..., 1] - theta[:, 0, 1:2]
    np.multiply(dx, dx, out=dx)
    np.multiply(dy, dy, out=dy)
    np.add(dx, dy, out=dx)
    np.sqrt(dx, out=dx)
    np.multiply(dx, -np.exp(np.clip(theta[:, 0, 2:3], S_MIN, S_MAX)), out=dx)
    np.add(dx, np.log(k), out=dx)
    return np.clip(dx, LN_P_MIN, LN_P_MAX, out=dx)


def log_posterior(theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float,
                  prior: Prior | None = None) -> NDArray:
    """Log-posterior (S,) up to a constant: minus the objective of ``models.estimator.likelihood``."""
    one = theta.shape[1] == 1 and k > 0 and pm.shape[0] == 1 and w.shape[0] == 1
    lp = log_p_one(theta, pos, k) if one else np.log(model_p_only(theta, pos, k))
    if kind == "binomial":
        if one:  # the sums over measurements as products with the weights (one row each)
            q = np.log1p(-np.exp(lp))
            ll = lp @ (w[0] * pm[0]) + q @ (w[0] * (1.0 - pm[0]))
        else:
            ll = np.sum(w * (pm * lp + (1.0 - pm) * np.log1p(-np.exp(lp))), axis=-1)
    else:
        lres = np.log(np.maximum(pm, P_EPS)) - lp
        ll = -0.5 * np.sum(w * lres * lres, axis=-1)
    if prior is not None:
        ll = ll - prior.terms(theta)[0]
    outside = np.any((theta[..., 2] < S_MIN) | (theta[..., 2] > S_MAX), axis=-1)
    return np.where(outside, -np.inf, ll)


def _t_draws(mean: NDArray, cov: NDArray, n: int, rng: np.random.Generator) -> tuple[NDArray, NDArray]:
    """n draws (n, D) of a Student-t and their log density (n,), up to a shared constant."""
    dim = mean.size
    chol = np.linalg.cholesky(cov)
    z = rng.standard_normal((n, dim))
    g = rng.chisquare(PROPOSAL_DF, size=(n, 1)) / PROPOSAL_DF
    x = mean + (z @ chol.T) / np.sqrt(g)
    sol = np.linalg.solve(chol, (x - mean).T).T
    maha = np.sum(sol * sol, axis=-1)
    logq = -0.5 * (PROPOSAL_DF + dim) * np.log1p(maha / PROPOSAL_DF) - np.sum(np.log(np.diag(chol)))
    return x, logq


def _psd(cov: NDArray, floor: NDArray) -> NDArray:
    """Symmetric, with eigenvalues at least ``floor`` (D,) scaled on the diagonal."""
    c = 0.5 * (cov + cov.T) + np.diag(floor)
    val, vec = np.linalg.eigh(c)
    return (vec * np.maximum(val, floor.min())) @ vec.T


def importance_moments(
    mean: NDArray, cov: NDArray, log_post: Callable[[NDArray], NDArray], rng: np.random.Generator,
    samples: int = 192, rounds: int = 2,
) -> tuple[NDArray, NDArray, float]:
    """Posterior mean (D,), covariance (D, D) and the last round's effective sample share.

    ``mean``/``cov``: the Laplace approximation (the fit and its covariance);
    ``log_post``: maps (S, D) parameter vectors to (S,) log-posteriors.
    """
    floor = np.maximum(np.diag(cov), 1e-12) * 1e-6
    m, c = np.asarray(mean, float), _psd(np.asarray(cov, float) * FIRST_INFLATION, floor)
    ess = 1.0
    for r in range(rounds):
        x, logq = _t_draws(m, c, samples, rng)
        lw = log_post(x) - logq
        lw -= np.max(lw)
        wgt = np.exp(lw)
        wgt /= wgt.sum()
        ess = float(1.0 / np.sum(wgt * wgt) / len(wgt))
        m = wgt @ x
        d = x - m
        post = (d * wgt[:, None]).T @ d
        if r + 1 < rounds:
            c = _psd(post * NEXT_INFLATION, floor)
        else:
            c = _psd(post, floor)
    return m, c, ess
