"""Posterior moments by importance sampling: they recover a known posterior from a wrong start."""
from __future__ import annotations

import numpy as np

from models.estimator.likelihood import Prior, objective
from models.estimator.posterior import importance_moments, log_posterior


def test_recovers_a_gaussian_wider_than_the_laplace_guess() -> None:
    true_mean = np.array([50.0, -20.0, -3.0])
    true_cov = np.array([[400.0, 120.0, 0.0], [120.0, 100.0, 0.0], [0.0, 0.0, 0.04]])
    prec = np.linalg.inv(true_cov)

    def log_post(x: np.ndarray) -> np.ndarray:
        d = x - true_mean
        return -0.5 * np.einsum("si,ij,sj->s", d, prec, d)

    guess_cov = np.diag([40.0, 40.0, 0.01])  # overconfident, wrong shape
    mean, cov, ess = importance_moments(true_mean + [10.0, 0.0, 0.0], guess_cov, log_post, np.random.default_rng(3), 2000, 3)
    assert np.allclose(mean[:2], true_mean[:2], atol=3.0)
    assert 0.7 < cov[0, 0] / true_cov[0, 0] < 1.4 and 0.7 < cov[1, 1] / true_cov[1, 1] < 1.4
    assert 0.0 < ess <= 1.0


def test_log_posterior_is_minus_the_objective() -> None:
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(1, 30, 2)) * 20
    pm = rng.binomial(20, 0.1, size=(1, 30)) / 20
    w = np.full((1, 30), 20.0)
    theta = np.array([[[30.0, 5.0, -3.4]], [[-10.0, 40.0, -2.9]]])
    prior = Prior(np.array([[0.0, 0.0, -3.3]]), np.diag([0.0, 0.0, 1.5])[None])
    for kind in ("binomial", "loggauss"):
        want = -objective(theta, np.repeat(pos, 2, 0), np.repeat(pm, 2, 0), np.repeat(w, 2, 0), kind, 1.0, prior)[0]
        got = log_posterior(theta, pos, pm, w, kind, 1.0, prior)
        assert np.allclose(got - got[0], want - want[0])
