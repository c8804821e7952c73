"""The GCN's answer taken as a prior, combined with the measurement likelihood: the snapshot
posterior behind ``antijam estimate`` and the tracker's seed.

Why: the GCN alone beats least squares in most bands (it carries a prior: where jammers
and swarms usually are, how strong jammers usually are), while the maximum-likelihood
fit alone is what the Cramér-Rao bound limits. Multiplying the two keeps the GCN's prior
where the data are weak and lets the likelihood win where they are strong (close to the
jammer, where the GCN is coarser than the fit).

How, per snapshot (arrays with a batch axis B; the one-snapshot path calls the same
functions with B = 1):

1. Prior: the GCN's calibrated position covariance and its ln r_tau variance, as a
   Gaussian on (x, y, s) (s = ln beta = ln ln(k/P_tau) - ln r_tau, so var(s) = var(ln r_tau)).
2. The maximum-a-posteriori fit under that prior (from ``map_start``, the product of the
   prior and the likelihood fit's Gaussian approximation) and its Laplace covariance.
3. Prior-data conflict: d2 = (theta_ML - mu)^T (Sigma_prior + Sigma_ML)^-1 (theta_ML - mu),
   about chi-square with 3 degrees of freedom when the GCN's training applies. The prior
   is a two-part mixture (the GCN, or "the GCN does not apply" with a flat prior), and the
   weight of the GCN part falls with d2 (``prior_weight``): a logistic step at
   ``CONFLICT_D2``. The answer is the mixture's mean and covariance (moment matched): with
   a conflict it moves to the likelihood fit, and the covariance widens by the spread
   between the two answers.
4. Calibration (``CALIBRATION``): the GCN's answer and the likelihood come from the same
   measurements, so the product counts them twice and its Laplace covariance is too narrow
   (its 90% region held the truth 55-80% of the time). Each part's covariance is scaled by
   a factor per noise model and per estimated range, measured by
   ``python -m models.lab.posterior_calibration`` on seed 50 (``antijam eval`` uses 1-3).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.estimator.likelihood import NoiseModel, Prior, covariance, fit, s_from_r_tau

# d2 at which the GCN's part of the prior has weight 1/2 (chi-square, 3 dof: 99.9% is 16.3).
CONFLICT_D2 = 16.0
# Levenberg-Marquardt iterations of the MAP fit at most (it starts close: ``map_start``);
# with 8 the batch and the one-snapshot fits agree to 1e-3 of a standard deviation (tested).
MAP_ITERS = 8
# Estimated range bins (m, from the swarm centroid) of the calibration factors.
CAL_RANGES_M = (30.0, 60.0, 100.0)
# Factors on the covariance, per noise key, part ("map": the posterior's Laplace covariance;
# "ml": the likelihood fit's) and range bin (< 30, 30-60, 60-100, > 100 m): (position, s).
# Measured by ``python -m models.lab.posterior_calibration`` (seed 50, 3,000 snapshots a noise).
CALIBRATION: dict[str, dict[str, tuple[tuple[float, float], ...]]] = {
    'window 20': {
        'map': ((3.43, 2.28), (3.27, 1.84), (5.25, 1.27), (4.97, 1.27)),
        'ml': ((23.34, 4.52), (2.87, 1.0), (1.0, 1.0), (1.0, 1.0)),
    },
    'window 100': {
        'map': ((2.41, 2.25), (2.27, 2.35), (2.28, 2.02), (6.76, 1.39)),
        'ml': ((4.3, 2.42), (2.78, 1.23), (1.59, 1.0), (1.0, 1.0)),
    },
    'lognormal': {
        'map': ((2.1, 2.28), (2.1, 2.55), (1.95, 2.23), (2.11, 2.24)),
        'ml': ((2.01, 1.56), (1.18, 1.0), (1.0, 1.0), (1.0, 1.0)),
    },
}


def noise_key(noise: NoiseModel) -> str:
    """The calibration's row for a noise model: short windows, long windows, or log-normal."""
    if noise.kind == "window":
        return "window 20" if noise.window_packets <= 40 else "window 100"
    return "lognormal"


def gcn_prior(xy: NDArray, cov_xy: NDArray, r_tau_m: NDArray, r_tau_std_m: NDArray, p_tau: float,
              k: float) -> tuple[NDArray, NDArray]:
    """The GCN's answers (xy (B, 2), cov_xy (B, 2, 2), r_tau and its std (B,)) as a Gaussian
    on (x, y, s): mean (B, 3), covariance (B, 3, 3)."""
    r = np.maximum(np.asarray(r_tau_m, dtype=float), 0.5)
    mean = np.concatenate([xy, s_from_r_tau(r, p_tau, k)[:, None]], axis=1)
    cov = np.zeros((mean.shape[0], 3, 3))
    cov[:, :2, :2] = cov_xy
    cov[:, 2, 2] = np.maximum(np.asarray(r_tau_std_m, dtype=float) / r, 1e-3) ** 2
    return mean, cov


def conflict_d2(theta_ml: NDArray, cov_ml: NDArray, mean: NDArray, cov: NDArray) -> NDArray:
    """Prior-data conflict (B,): the likelihood fit's Mahalanobis distance from the prior."""
    d = theta_ml - mean
    return np.einsum("bi,bi->b", d, np.linalg.solve(cov + cov_ml, d[..., None])[..., 0])


def prior_weight(d2: NDArray) -> NDArray:
    """Weight (B,) of the GCN's part of the prior: 1 without conflict, 0 with a strong one."""
    return 1.0 / (1.0 + np.exp(np.clip(0.5 * (d2 - CONFLICT_D2), -50.0, 50.0)))


def calibrate(cov: NDArray, theta: NDArray, centre: NDArray, noise: NoiseModel, part: str) -> NDArray:
    """``cov`` (B, 3, 3) scaled by ``CALIBRATION`` for the range of ``theta`` (B, 3) from ``centre`` (B, 2)."""
    table = np.asarray(CALIBRATION[noise_key(noise)][part])  # (bins, 2)
    rng_m = np.linalg.norm(theta[:, :2] - centre, axis=1)
    f = table[np.digitize(rng_m, CAL_RANGES_M)]  # (B, 2)
    root = np.sqrt(np.stack([f[:, 0], f[:, 0], f[:, 1]], axis=1))
    return cov * root[:, :, None] * root[:, None, :]


def mixture(w: NDArray, th_a: NDArray, cov_a: NDArray, th_b: NDArray, cov_b: NDArray) -> tuple[NDArray, NDArray]:
    """Mean (B, 3) and covariance (B, 3, 3) of ``w`` N(th_a, cov_a) + (1 - w) N(th_b, cov_b)."""
    wa = w[:, None]
    mean = wa * th_a + (1.0 - wa) * th_b
    d = th_a - th_b
    spread = (w * (1.0 - w))[:, None, None] * d[:, :, None] * d[:, None, :]
    return mean, wa[..., None] * cov_a + (1.0 - wa[..., None]) * cov_b + spread


def combine(th_map: NDArray, cov_map: NDArray, th_ml: NDArray, cov_ml: NDArray, d2: NDArray, centre: NDArray,
            noise: NoiseModel) -> tuple[NDArray, NDArray]:
    """The posterior's answer (B, 3) and calibrated covariance (B, 3, 3) from its two parts."""
    a = calibrate(cov_map, th_map, centre, noise, "map")
    b = calibrate(cov_ml, th_ml, centre, noise, "ml")
    return mixture(prior_weight(d2), th_map, a, th_ml, b)


@dataclass
class Parts:
    """The posterior's two parts for B snapshots, before calibration: the MAP fit and its
    Laplace covariance, the likelihood fit and its covariance, the conflict d2, the centroids."""

    th_map: NDArray
    cov_map: NDArray
    th_ml: NDArray
    cov_ml: NDArray
    d2: NDArray
    centre: NDArray

    def combine(self, noise: NoiseModel) -> tuple[NDArray, NDArray]:
        """The answer (B, 3) and its calibrated covariance (B, 3, 3)."""
        return combine(self.th_map, self.cov_map, self.th_ml, self.cov_ml, self.d2, self.centre, noise)


def map_start(mean: NDArray, cov: NDArray, theta_ml: NDArray, cov_ml: NDArray) -> NDArray:
    """Start (B, 3) of the MAP fit: the product of the prior and the likelihood fit's Gaussian
    approximation (the MAP itself where the likelihood is Gaussian in (x, y, s))."""
    p_a, p_b = np.linalg.inv(cov), np.linalg.inv(cov_ml)
    rhs = np.einsum("bij,bj->bi", p_a, mean) + np.einsum("bij,bj->bi", p_b, theta_ml)
    return np.linalg.solve(p_a + p_b, rhs[..., None])[..., 0]


def map_batch(mean: NDArray, cov: NDArray, theta_ml: NDArray, cov_ml: NDArray, pos: NDArray, pm: NDArray,
              noise: NoiseModel, k: float) -> tuple[NDArray, NDArray]:
    """The MAP fit (B, 3) under the prior (mean (B, 3), cov (B, 3, 3)) and its Laplace covariance."""
    start = map_start(mean, cov, theta_ml, cov_ml)
    th, _, fisher = fit(start[:, None, :], pos, pm, noise.weights(pm), noise.objective, k, iters=MAP_ITERS,
                        prior=Prior(mean, np.linalg.inv(cov)))
    return th[:, 0, :], covariance(fisher)


def parts_batch(mean: NDArray, cov: NDArray, theta_ml: NDArray, cov_ml: NDArray, pos: NDArray, pm: NDArray,
                noise: NoiseModel, k: float) -> Parts:
    """Both parts of the posterior of B snapshots, before calibration."""
    th_map, cov_map = map_batch(mean, cov, theta_ml, cov_ml, pos, pm, noise, k)
    return Parts(th_map, cov_map, theta_ml, cov_ml, conflict_d2(theta_ml, cov_ml, mean, cov), pos.mean(axis=1))


def posterior_batch(mean: NDArray, cov: NDArray, theta_ml: NDArray, cov_ml: NDArray, pos: NDArray, pm: NDArray,
                    noise: NoiseModel, k: float) -> tuple[NDArray, NDArray]:
    """The posterior's answer (B, 3) and calibrated covariance (B, 3, 3) of B snapshots."""
    return parts_batch(mean, cov, theta_ml, cov_ml, pos, pm, noise, k).combine(noise)
