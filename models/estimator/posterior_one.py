"""The snapshot posterior (``models.estimator.gcn_posterior``) for one snapshot, without a
batch axis: the ``antijam estimate`` path and the tracker's prior.

Why a second copy: numpy's per-call overhead on (1, 3, 3) arrays is most of the cost of a
six-vehicle snapshot (the batch functions took 1.1 ms where the budget is 1 ms). The
steps are the batch path's, in the same order, on 3-vectors and 3x3 matrices, and the
MAP fit and the mirror image's likelihood share one ``single_fit.OneProblem``. Its
answer is the batch path's (``tests/models/estimator/test_fast_estimator.py``).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from models.estimator import gcn_posterior as gp
from models.estimator import region_scale
from models.estimator.likelihood import NoiseModel
from models.estimator.single_fit import OneProblem, PriorOne, covariance_one, fit_one


def _logistic(x: float) -> float:
    return 1.0 / (1.0 + math.exp(min(max(x, -50.0), 50.0)))


def dispersion_one(dev: float, dof: int) -> float:
    """``gcn_posterior.dispersion`` of one fit."""
    d = float(max(dof, 1))
    excess = max(dev / d - 1.0, 0.0)
    if gp.DISPERSION_F_CORRECTION:
        excess *= d * (0.1 ** (-2.0 / d) - 1.0) / gp.CHI2_2_90
    return min(1.0 + excess, gp.DISPERSION_MAX)


def _mirror(theta: NDArray, pos: NDArray, prob: OneProblem, prec: NDArray, mean: NDArray, w: float,
            phi: float) -> tuple[NDArray, float]:
    """``gcn_posterior.mirror_image`` of one answer: (displacement (3,), probability)."""
    c = pos.mean(axis=0)
    x = pos - c
    val, vec = np.linalg.eigh(x.T @ x)
    line = 1.0 - val[0] / max(val[1], 1e-300)
    u = vec[:, -1]
    r = theta[:2] - c
    img = theta.copy()
    img[:2] = c + 2.0 * float(r @ u) * u - r
    gap_dev = 2.0 * (prob.evaluate(*img.tolist())[0] - prob.evaluate(*theta.tolist())[0])
    da, db = theta - mean, img - mean
    gap = (gap_dev + w * (float(db @ prec @ db) - float(da @ prec @ da))) / phi
    return img - theta, line * _logistic(0.5 * gap)


def posterior_one(mean: NDArray, prior_cov: NDArray, r_tau_gcn_m: float, th_ml: NDArray, cov_ml: NDArray,
                  dev: float, pos: NDArray, pm: NDArray, noise: NoiseModel, k: float) -> tuple[NDArray, NDArray]:
    """The posterior's answer (3,) and calibrated covariance (3, 3) of one snapshot (pos (N, 2),
    pm (N,)) from the GCN's prior (``mean`` (3,), ``prior_cov`` (3, 3)) and the likelihood fit
    (``th_ml``, ``cov_ml``, its deviance ``dev``): ``gcn_posterior.parts_batch`` then ``Parts.combine``."""
    w_meas = noise.weights(pm)
    phi = dispersion_one(dev, int(np.sum(w_meas > 0)) - 3)
    cov_q = cov_ml * phi
    d = th_ml - mean
    d2 = float(d @ np.linalg.solve(prior_cov * phi + cov_q, d))
    cov_t = prior_cov * max((gp.PRIOR_T_NU + d2) / (gp.PRIOR_T_NU + 3.0), 1.0)
    prec, prec_ml = np.linalg.inv(cov_t), np.linalg.inv(cov_q)
    start = np.linalg.solve(prec + prec_ml, prec @ mean + prec_ml @ th_ml)
    prob = OneProblem(pos, pm, w_meas, noise.objective, k)
    th_map, _, fisher = fit_one(start, pos, pm, w_meas, noise.objective, k, iters=gp.MAP_ITERS,
                                prior=PriorOne(mean, prec), problem=prob)
    w = _logistic(0.5 * (d2 - gp.CONFLICT_D2)) * _logistic((r_tau_gcn_m - gp.SUPPORT_EDGE_M) / gp.SUPPORT_SOFTNESS_M)
    answer = w * th_map + (1.0 - w) * th_ml
    mirror, p_mirror = _mirror(answer, pos, prob, prec, mean, w, phi)
    gap = th_map - th_ml
    cov = w * covariance_one(fisher) * phi + (1.0 - w) * cov_q + w * (1.0 - w) * np.outer(gap, gap)
    ridge = _ridge_one(answer, pos, prob, phi)
    f = _features_one(answer, cov, pos, pm, phi, w, d2, p_mirror, ridge)
    c_pos, c_s = region_scale.scales(gp.noise_key(noise), f[None])
    stated = region_scale.apply(cov[None], c_pos, c_s)[0] + ridge
    return answer, stated + p_mirror * np.outer(mirror, mirror)


def _ridge_one(theta: NDArray, pos: NDArray, prob: OneProblem, phi: float) -> NDArray:
    """``gcn_posterior.ridge_moment`` of one answer, on floats (``OneProblem.evaluate``)."""
    cx, cy = float(pos[:, 0].mean()), float(pos[:, 1].mean())
    x0, y0, s0 = float(theta[0]), float(theta[1]), float(theta[2])
    rx, ry = x0 - cx, y0 - cy
    nll0 = prob.evaluate(x0, y0, s0)[0]
    pts, wts = [], []
    for lam, ln_lam, c, sn in _GRID:
        x, y, s = cx + lam * (c * rx - sn * ry), cy + lam * (sn * rx + c * ry), s0 - ln_lam
        gap = (prob.evaluate(x, y, s)[0] - nll0) / phi  # half the deviance gap
        pts.append((x - x0, y - y0, s - s0))
        wts.append(math.exp(-min(max(gap, -25.0), 100.0)))
    total = 1.0 + sum(wts)
    d = np.array(pts)
    return (d * (np.array(wts) / total)[:, None]).T @ d


def _ridge_grid() -> list[tuple[float, float, float, float]]:
    """(factor, ln factor, cos, sin) of ``gcn_posterior.ridge_points``'s grid, the answer left out."""
    out = []
    for lam in gp.RIDGE_FACTORS:
        for deg in gp.RIDGE_BEARINGS_DEG:
            if lam == 1.0 and deg == 0.0:
                continue
            a = math.radians(deg)
            out.append((lam, math.log(lam), math.cos(a), math.sin(a)))
    return out


_GRID = _ridge_grid()


def _features_one(theta: NDArray, cov: NDArray, pos: NDArray, pm: NDArray, phi: float, w: float, d2: float,
                  p_mirror: float, ridge: NDArray) -> NDArray:
    """``region_scale.features`` of one answer."""
    c = pos.mean(axis=0)
    ln_range = math.log(max(math.hypot(theta[0] - c[0], theta[1] - c[1]), 1.0))
    ln_std = 0.5 * math.log(max(cov[0, 0] + cov[1, 1], 1e-6))
    x = pos - c
    spread = math.sqrt(float(np.mean(np.sum(x * x, axis=1))))
    n = pos.shape[0]
    return np.array([
        1.0, ln_range, ln_std, ln_range * ln_std, -theta[2], float(pm.max()), float(pm.mean()),
        float(np.mean(pm > region_scale.LOSSY_P)), math.log(max(phi, 1.0)), w, math.log1p(max(d2, 0.0)), p_mirror,
        math.log(max(spread, 1.0)), math.log(max(n, 1)), 0.5 * math.log(max(ridge[0, 0] + ridge[1, 1], 1e-2)),
    ])
