"""The snapshot posterior (``models.estimator.gcn_posterior``) for one snapshot, without a
batch axis: the ``antijam estimate`` path and the tracker's prior.

Why a second copy: numpy's per-call overhead on (1, 3, 3) arrays is most of the cost of a
six-vehicle snapshot (the batch functions took 1.1 ms where the budget is 1 ms). The
steps are the batch path's, in the same order, on Python floats (3-vectors, and 3x3s as
their upper triangles, inverted by cofactors), and the likelihood fit, the MAP fit, the
mirror image and the ridge share one ``single_fit.OneProblem`` (the last two through
``OneProblem.nll``: no gradient). Its answer is the batch path's
(``tests/models/estimator/test_fast_estimator.py``).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from models.estimator import gcn_posterior as gp
from models.estimator import region_scale
from models.estimator.likelihood import NoiseModel
from models.estimator.single_fit import Grad, OneProblem, PriorOne, Sym3, cofactors3, covariance_one, fit_one, full3, solve3


def _logistic(x: float) -> float:
    return 1.0 / (1.0 + math.exp(min(max(x, -50.0), 50.0)))


def dispersion_one(dev: float, dof: int) -> float:
    """``gcn_posterior.dispersion`` of one fit."""
    d = float(max(dof, 1))
    excess = max(dev / d - 1.0, 0.0)
    if gp.DISPERSION_F_CORRECTION:
        excess *= d * (0.1 ** (-2.0 / d) - 1.0) / gp.CHI2_2_90
    return min(1.0 + excess, gp.DISPERSION_MAX)


def _sym(m: NDArray) -> Sym3:
    """The upper triangle of a symmetric 3x3 as floats (``single_fit.Sym3``)."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = m.tolist()
    return a00, a01, a02, a11, a12, a22


def _inv(a: Sym3) -> Sym3 | None:
    """The inverse of a symmetric 3x3 by cofactors; None where it is numerically singular."""
    det, (c00, c01, c02, c11, c12, c22) = cofactors3(a)
    if not abs(det) > 1e-13 * abs(a[0] * a[3] * a[5]):
        return None
    return c00 / det, c01 / det, c02 / det, c11 / det, c12 / det, c22 / det


def _mul(a: Sym3, v: Grad) -> Grad:
    a00, a01, a02, a11, a12, a22 = a
    return (a00 * v[0] + a01 * v[1] + a02 * v[2], a01 * v[0] + a11 * v[1] + a12 * v[2],
            a02 * v[0] + a12 * v[1] + a22 * v[2])


def _quad(a: Sym3, v: Grad) -> float:
    m = _mul(a, v)
    return v[0] * m[0] + v[1] * m[1] + v[2] * m[2]


def _centre(pos: NDArray) -> tuple[float, float]:
    c = pos.mean(axis=0).tolist()
    return c[0], c[1]


def _main_axis(pos: NDArray, cx: float, cy: float) -> tuple[float, float, float]:
    """(u_x, u_y, 1 - lambda_min / lambda_max) of the swarm's scatter about its centroid, the
    2x2 eigenproblem in closed form (``numpy.linalg.eigh`` cost more than the rest of the
    mirror term); u is the main axis (its sign does not matter: the reflection uses u u^T)."""
    x, y = pos[:, 0] - cx, pos[:, 1] - cy
    a, b, c = float(x @ x), float(x @ y), float(y @ y)
    half, mid = 0.5 * (a - c), 0.5 * (a + c)
    rad = math.hypot(half, b)
    big = mid + rad
    small = (a * c - b * b) / big if big > 0.0 else 0.0
    line = 1.0 - small / max(big, 1e-300)
    ux, uy = (big - c, b) if a >= c else (b, big - a)
    norm = math.hypot(ux, uy)
    if not norm > 0.0:
        return 1.0, 0.0, line
    return ux / norm, uy / norm, line


def _mirror(theta: Grad, nll0: float, cx: float, cy: float, pos: NDArray, prob: OneProblem, prec: Sym3,
            mean: Grad, w: float, phi: float) -> tuple[Grad, float]:
    """``gcn_posterior.mirror_image`` of one answer (its nll ``nll0``): (displacement, probability)."""
    ux, uy, line = _main_axis(pos, cx, cy)
    rx, ry = theta[0] - cx, theta[1] - cy
    ru = 2.0 * (rx * ux + ry * uy)
    img = (cx + ru * ux - rx, cy + ru * uy - ry, theta[2])
    gap_dev = 2.0 * (prob.nll(*img) - nll0)
    da = (theta[0] - mean[0], theta[1] - mean[1], theta[2] - mean[2])
    db = (img[0] - mean[0], img[1] - mean[1], img[2] - mean[2])
    gap = (gap_dev + w * (_quad(prec, db) - _quad(prec, da))) / phi
    return (img[0] - theta[0], img[1] - theta[1], 0.0), line * _logistic(0.5 * gap)


def posterior_one(mean: NDArray, prior_cov: NDArray, r_tau_gcn_m: float, th_ml: NDArray, cov_ml: NDArray,
                  dev: float, pos: NDArray, pm: NDArray, noise: NoiseModel, k: float,
                  prob: OneProblem | None = None) -> tuple[NDArray, NDArray]:
    """The posterior's answer (3,) and calibrated covariance (3, 3) of one snapshot (pos (N, 2),
    pm (N,)) from the GCN's prior (``mean`` (3,), ``prior_cov`` (3, 3)) and the likelihood fit
    (``th_ml``, ``cov_ml``, its deviance ``dev``): ``gcn_posterior.parts_batch`` then ``Parts.combine``.
    ``prob``: the measurements already prepared (``single_fit.OneProblem``) for this noise."""
    if prob is None:
        prob = OneProblem(pos, pm, noise.weights(pm), noise.objective, k)
    phi = dispersion_one(dev, prob.used - 3)
    cq = tuple(v * phi for v in _sym(cov_ml))
    pc = _sym(prior_cov)
    mu, ml = tuple(mean.tolist()), tuple(th_ml.tolist())
    d = (ml[0] - mu[0], ml[1] - mu[1], ml[2] - mu[2])
    both = _inv(tuple(p * phi + q for p, q in zip(pc, cq)))
    d2 = _quad(both, d) if both is not None else float(d @ np.linalg.solve(prior_cov * phi + cov_ml * phi, d))
    t = max((gp.PRIOR_T_NU + d2) / (gp.PRIOR_T_NU + 3.0), 1.0)
    prec = _inv(tuple(p * t for p in pc)) or _sym(np.linalg.inv(prior_cov * t))
    prec_ml = _inv(cq) or _sym(np.linalg.inv(cov_ml * phi))
    rhs = tuple(a + b for a, b in zip(_mul(prec, mu), _mul(prec_ml, ml)))
    start = solve3(tuple(a + b for a, b in zip(prec, prec_ml)), rhs)  # type: ignore[arg-type]
    th_map, _, fisher = fit_one(np.array(start), pos, pm, None, noise.objective, k, iters=gp.MAP_ITERS,
                                prior=PriorOne(mu, prec), problem=prob)
    w = _logistic(0.5 * (d2 - gp.CONFLICT_D2)) * _logistic((r_tau_gcn_m - gp.SUPPORT_EDGE_M) / gp.SUPPORT_SOFTNESS_M)
    cx, cy = _centre(pos)
    tm = th_map.tolist()
    answer = (w * tm[0] + (1.0 - w) * ml[0], w * tm[1] + (1.0 - w) * ml[1], w * tm[2] + (1.0 - w) * ml[2])
    nll0 = prob.nll(*answer)
    mirror, p_mirror = _mirror(answer, nll0, cx, cy, pos, prob, prec, mu, w, phi)
    gap = np.array([tm[0] - ml[0], tm[1] - ml[1], tm[2] - ml[2]])
    cov = w * covariance_one(fisher) * phi + (1.0 - w) * full3(cq) + w * (1.0 - w) * np.outer(gap, gap)
    ridge = _ridge_one(answer, nll0, cx, cy, prob, phi)
    f = _features_one(answer, cov, cx, cy, pos, pm, phi, w, d2, p_mirror, ridge)
    scaled = region_scale.region_one(gp.noise_key(noise), f, cov) + ridge
    stated = w * scaled + (1.0 - w) * (full3(cq) + ridge)  # ``gcn_posterior.stated_region``
    dm = np.array(mirror)
    stated = stated + p_mirror * np.outer(dm, dm)
    blended = _near_blend(tm, mu, ml, cx, cy, gp.noise_key(noise))
    if blended is tm:
        return np.array(answer), stated
    shift = (w * (blended[0] - tm[0]), w * (blended[1] - tm[1]), w * (blended[2] - tm[2]))
    return np.array([a + b for a, b in zip(answer, shift)]), _holding_both(stated, shift)


def _holding_both(cov: NDArray, shift: Grad) -> NDArray:
    """``gcn_posterior.holding_both`` of one covariance (3, 3) and move, on floats."""
    inv = _inv(_sym(cov))
    m = _quad(inv, shift) if inv is not None else float(np.dot(shift, np.linalg.solve(cov, shift)))
    r = math.sqrt(max(m, 0.0) / gp.CHI2_2_90)
    if not r > 1e-12:
        return cov
    v = np.array(shift)
    return (1.0 + r) * cov + ((1.0 + 1.0 / r) / gp.CHI2_2_90) * np.outer(v, v)


def _near_blend(tm: list[float], mu: Grad, ml: Grad, cx: float, cy: float, key: str) -> list[float]:
    """``gcn_posterior.near_blend`` of one MAP answer ``tm`` (GCN's answer ``mu``, the fit's ``ml``)."""
    params = region_scale.blend(key)
    if params is None:
        return tm
    a, r0, width = params
    g = _logistic((math.hypot(ml[0] - cx, ml[1] - cy) - r0) / width)
    return [t + g * (a * m + (1.0 - a) * q - t) for t, m, q in zip(tm, mu, ml)]


def _ridge_one(theta: Grad, nll0: float, cx: float, cy: float, prob: OneProblem, phi: float) -> NDArray:
    """``gcn_posterior.ridge_moment`` of one answer (its nll ``nll0``), on floats (``OneProblem.nll``)."""
    x0, y0, s0 = theta
    rx, ry = x0 - cx, y0 - cy
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    total = 1.0
    for lam, ln_lam, c, sn in _GRID:
        x, y, s = cx + lam * (c * rx - sn * ry), cy + lam * (sn * rx + c * ry), s0 - ln_lam
        gap = (prob.nll(x, y, s) - nll0) / phi  # half the deviance gap
        wt = math.exp(-min(max(gap, -25.0), 100.0))
        total += wt
        a, b, e = x - x0, y - y0, s - s0
        m00 += wt * a * a
        m01 += wt * a * b
        m02 += wt * a * e
        m11 += wt * b * b
        m12 += wt * b * e
        m22 += wt * e * e
    return full3((m00, m01, m02, m11, m12, m22)) * (1.0 / total)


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


def _features_one(theta: Grad, cov: NDArray, cx: float, cy: float, pos: NDArray, pm: NDArray, phi: float, w: float,
                  d2: float, p_mirror: float, ridge: NDArray) -> list[float]:
    """``region_scale.features`` of one answer."""
    ln_range = math.log(max(math.hypot(theta[0] - cx, theta[1] - cy), 1.0))
    ln_std = 0.5 * math.log(max(float(cov[0, 0] + cov[1, 1]), 1e-6))
    n = pos.shape[0]
    x, y = pos[:, 0] - cx, pos[:, 1] - cy
    spread = math.sqrt(float(x @ x + y @ y) / n)
    p = pm.tolist()
    return [
        1.0, ln_range, ln_std, ln_range * ln_std, -theta[2], max(p), sum(p) / n,
        sum(v > region_scale.LOSSY_P for v in p) / n, math.log(max(phi, 1.0)), w, math.log1p(max(d2, 0.0)), p_mirror,
        math.log(max(spread, 1.0)), math.log(max(n, 1)), 0.5 * math.log(max(float(ridge[0, 0] + ridge[1, 1]), 1e-2)),
    ]
