"""The measurement likelihood of the jamming model and a batched Fisher-scoring fit.

Every classical estimator, the Cramér-Rao bound and the flight tracker share this core.

Parameters: each jammer is ``(x_j, y_j, s)`` with ``s = ln(beta)``, ``beta = -ln(A) > 0``,
so ``P_j = k exp(-beta r)`` keeps 0 < A < 1 for every real ``s``, and
``r_tau = ln(k / P_tau) / beta``, that is ``ln r_tau = ln ln(k / P_tau) - s``: the third
parameter is the log of the danger radius, up to sign and a constant. With J jammers the
parameter vector is ``(x_1, y_1, s_1, ..., x_J, y_J, s_J)`` and
``P = 1 - prod_j (1 - P_j)`` (independent events, DESIGN).

Two objectives (negative log-likelihoods up to constants):

- ``binomial``: P counted from windows of ``n`` packets, ``-sum n [p ln P + (1-p) ln(1-P)]``;
  a window with no loss (p = 0) is information too (it says P is small there).
- ``loggauss``: Gaussian residuals of ``ln p``, ``0.5 sum w (ln p - ln P)^2`` with
  ``w = 1 / var(ln p)``: the log-normal noise model, and least squares on ln P.

The fit is Levenberg-Marquardt on Fisher scoring (the expected Hessian ``J^T W J``),
vectorised over a batch of B independent problems of M measurements each; a weight of 0
marks a missing measurement, so problems of different sizes share one batch.
``models.estimator.single_fit`` is the same algorithm for one problem and one jammer (the snapshot
estimator's hot path), without the batch axis.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.world.jamming import P_EPS

# Bounds on s = ln(beta): beta in [1e-4, 1] 1/m, that is A in [0.37, 0.9999]; for
# P_tau = 0.5, k = 1 the danger radius stays in [0.7 m, 6.9 km].
S_MIN, S_MAX = float(np.log(1e-4)), 0.0
# P's clip ([P_EPS, 1 - P_EPS]) on the log scale, for the likelihoods that work on ln P.
LN_P_MIN, LN_P_MAX = float(np.log(P_EPS)), float(np.log1p(-P_EPS))
# Jammer positions stay within this distance (m) of the measurements' centroid.
MAX_RANGE_M = 3000.0
# Exact P is fitted as log-normal with this tiny sigma (a weight, not a noise claim).
EXACT_SIGMA = 1e-3


@dataclass(frozen=True)
class NoiseModel:
    """How each P was measured: ``window`` (binomial counts of ``window_packets``),
    ``lognormal`` (``p exp(N(0, lognormal_sigma))``) or ``exact``."""

    kind: str = "window"
    window_packets: int = 100
    lognormal_sigma: float = 0.1

    @property
    def objective(self) -> str:
        """The likelihood that matches this noise: ``binomial`` or ``loggauss``."""
        return "binomial" if self.kind == "window" else "loggauss"

    def weights(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per-measurement weight of the matching objective: packets, or 1 / sigma^2."""
        if self.kind == "window":
            return np.full(np.shape(p), float(self.window_packets))
        sigma = self.lognormal_sigma if self.kind == "lognormal" else EXACT_SIGMA
        return np.where(np.asarray(p) > 0, 1.0 / max(sigma, EXACT_SIGMA) ** 2, 0.0)


def noise_for(window_packets: int | None, lognormal_sigma: float = 0.1) -> NoiseModel:
    """The noise model of a snapshot: windows when it says how many packets, else log-normal."""
    if window_packets:
        return NoiseModel("window", int(window_packets), lognormal_sigma)
    return NoiseModel("lognormal", 100, lognormal_sigma)


def s_from_r_tau(r_tau_m: NDArray[np.float64] | float, p_tau: float, k: float) -> NDArray[np.float64]:
    """The parameter s = ln(beta) of a jammer with danger radius ``r_tau_m`` (m)."""
    return np.log(np.log(k / p_tau) / np.asarray(r_tau_m, dtype=float))


def r_tau_from_s(s: NDArray[np.float64] | float, p_tau: float, k: float) -> NDArray[np.float64]:
    """Danger radius (m) of a jammer with parameter s."""
    return np.log(k / p_tau) / np.exp(np.asarray(s, dtype=float))


def strength_from_s(s: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """A = exp(-beta), in (0, 1)."""
    return np.exp(-np.exp(np.asarray(s, dtype=float)))


def model_p(theta: NDArray[np.float64], pos: NDArray[np.float64], k: float) -> tuple[NDArray, NDArray]:
    """Model P (B, M) and its Jacobian dP/dtheta (B, M, 3J).

    ``theta`` (B, J, 3) as (x, y, s); ``pos`` (B, M, 2) measurement positions (m).
    """
    if theta.shape[1] == 1:
        return _model_p_one(theta[:, 0, :], pos, k)
    d = pos[:, :, None, :] - theta[:, None, :, :2]  # (B, M, J, 2)
    r = np.maximum(np.sqrt(np.sum(d * d, axis=-1)), 1e-6)  # (B, M, J)
    beta = np.exp(theta[:, None, :, 2])  # (B, 1, J)
    pj = np.clip(k * np.exp(-beta * r), P_EPS, 1.0 - P_EPS)
    bp = beta * pj
    dpj = np.stack([bp * d[..., 0] / r, bp * d[..., 1] / r, -bp * r], axis=-1)  # (B, M, J, 3)
    surv = 1.0 - pj
    total = np.prod(surv, axis=-1, keepdims=True)
    others = total / surv
    p = np.clip(1.0 - total[..., 0], P_EPS, 1.0 - P_EPS)
    jac = (others[..., None] * dpj).reshape(pos.shape[0], pos.shape[1], -1)
    return p, jac


def _model_p_one(theta: NDArray, pos: NDArray, k: float) -> tuple[NDArray, NDArray]:
    """``model_p`` for one jammer (theta (B, 3)): the common case, with fewer temporaries."""
    dx = pos[..., 0] - theta[:, 0:1]
    dy = pos[..., 1] - theta[:, 1:2]
    r = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
    beta = np.exp(theta[:, 2:3])
    p = np.clip(k * np.exp(-beta * r), P_EPS, 1.0 - P_EPS)
    jac = np.empty(p.shape + (3,))
    bp = beta * p
    jac[..., 2] = -bp * r
    bp /= r
    jac[..., 0] = bp * dx
    jac[..., 1] = bp * dy
    return p, jac


def deviance(theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float = 1.0) -> NDArray:
    """Goodness of fit (B,): twice the nll above the saturated model's; about chi-square with
    (measurements - parameters) degrees of freedom when the model fits."""
    return deviance_at(objective(theta, pos, pm, w, kind, k)[0], pm, w, kind)


def deviance_at(nll: NDArray, pm: NDArray, w: NDArray, kind: str) -> NDArray:
    """``deviance`` from the nll (B,) at the fit (a fit returns it: no model evaluation)."""
    if kind != "binomial":
        return 2.0 * nll
    q = np.clip(pm, P_EPS, 1.0 - P_EPS)
    sat = -np.sum(w * (pm * np.log(q) + (1.0 - pm) * np.log1p(-q)), axis=-1)
    return 2.0 * (nll - sat)


@dataclass(frozen=True)
class Prior:
    """A Gaussian prior on the parameters: ``mean`` (B, 3J) and ``precision`` (B, 3J, 3J)
    (inverse covariance; zero rows leave a parameter free). With it ``objective`` and
    ``fit`` work on the negative log-posterior (MAP), and the "Fisher information" they
    return includes the prior's precision, so its inverse is the Laplace covariance."""

    mean: NDArray[np.float64]
    precision: NDArray[np.float64]

    def terms(self, theta: NDArray) -> tuple[NDArray, NDArray]:
        """(0.5 d^T P d (B,), P d (B, 3J)) at ``theta`` (B, J, 3)."""
        d = theta.reshape(theta.shape[0], -1) - self.mean
        pd = np.matmul(self.precision, d[..., None])[..., 0]
        return 0.5 * np.sum(d * pd, axis=-1), pd


def objective(
    theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float, prior: Prior | None = None
) -> tuple[NDArray, NDArray, NDArray]:
    """Negative log-likelihood (B,), its gradient (B, 3J) and Fisher information (B, 3J, 3J).

    ``pm`` (B, M) measured P, ``w`` (B, M) weights (packets for ``binomial``, 1/var(ln p)
    for ``loggauss``; 0 for a missing measurement). With ``prior``: the log-posterior's.
    """
    p, jac = model_p(theta, pos, k)
    if kind == "binomial":
        nll = -np.sum(w * (pm * np.log(p) + (1.0 - pm) * np.log1p(-p)), axis=-1)
        fw = w / (p * (1.0 - p))  # Fisher weight of dP
        grad = -np.matmul((fw * (pm - p))[:, None, :], jac)[:, 0, :]
        wj = jac
    else:
        lres = np.log(np.maximum(pm, P_EPS)) - np.log(p)
        nll = 0.5 * np.sum(w * lres * lres, axis=-1)
        fw = w
        wj = jac / p[..., None]  # d ln P / d theta
        grad = -np.matmul((w * lres)[:, None, :], wj)[:, 0, :]
    fisher = np.matmul(np.swapaxes(wj * fw[..., None], -1, -2), wj)
    if prior is not None:
        extra, pgrad = prior.terms(theta)
        nll, grad, fisher = nll + extra, grad + pgrad, fisher + prior.precision
    return nll, grad, fisher


def _clamp(theta: NDArray, center: NDArray) -> NDArray:
    out = theta.copy()
    out[..., 2] = np.clip(out[..., 2], S_MIN, S_MAX)
    off = out[..., :2] - center[:, None, :]
    dist = np.sqrt(np.sum(off * off, axis=-1, keepdims=True))
    scale = np.minimum(1.0, MAX_RANGE_M / np.maximum(dist, 1e-9))
    out[..., :2] = center[:, None, :] + off * scale
    return out


def fit(
    theta0: NDArray,
    pos: NDArray,
    pm: NDArray,
    w: NDArray,
    kind: str,
    k: float = 1.0,
    iters: int = 20,
    lam0: float = 1e-2,
    tol: float = 1e-7,
    prior: Prior | None = None,
) -> tuple[NDArray, NDArray, NDArray]:
    """Levenberg-Marquardt from ``theta0`` (B, J, 3): returns theta, nll (B,), Fisher (B, 3J, 3J).

    Each problem keeps its own damping; a step is taken only where it lowers the nll, so
    the returned nll never exceeds the start's. Each problem stops once it improves by no
    more than ``tol`` (relative), as ``single_fit.fit_one`` does, and the rest go on alone
    (most problems of a batch converge in a few steps: only the slow ones cost more).
    ``prior``: fit the posterior mode instead (see ``Prior``).
    """
    b, j, _ = theta0.shape
    wsum = np.maximum(np.sum(w, axis=-1, keepdims=True), 1e-300)
    center = np.sum(w[..., None] * pos, axis=1) / wsum
    theta = _clamp(np.asarray(theta0, dtype=float), center)
    nll, grad, fisher = objective(theta, pos, pm, w, kind, k, prior)
    lam = np.full(b, lam0)
    eye = np.eye(3 * j)
    # the problems still improving, each stopping by fit_one's rule: all of them at first (read
    # as views, without gathering), their indices once one has stopped
    act: slice | NDArray = slice(None)
    for _ in range(iters):
        some = isinstance(act, np.ndarray)
        if some and act.size == 0:
            break
        nll_a, l_a = nll[act], lam[act]
        cand, n2, g2, f2 = _step(fisher[act], grad[act], l_a, theta[act], center[act], eye, j, pos[act], pm[act], w[act],
                                 kind, k, _subset(prior, act, b))
        ok = n2 < nll_a
        gain = np.where(ok, nll_a - n2, 0.0)
        upd = act[ok] if some else ok
        theta[upd], nll[upd], grad[upd], fisher[upd] = cand[ok], n2[ok], g2[ok], f2[ok]
        lam[act] = np.clip(np.where(ok, l_a * 0.3, l_a * 10.0), 1e-7, 1e7)
        done = (gain <= tol * (np.abs(nll[act]) + 1e-9)) & (ok | (lam[act] > 1e3))
        if some or np.any(done):
            act = act[~done] if some else np.flatnonzero(~done)
    return theta, nll, fisher


def _step(f_a: NDArray, g_a: NDArray, l_a: NDArray, th_a: NDArray, c_a: NDArray, eye: NDArray, j: int,
          pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float,
          prior: Prior | None) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """One damped step of ``fit`` for the problems given: the candidate and its objective."""
    diag = np.einsum("bii->bi", f_a) + 1e-9
    step = -solve_batch(f_a + (l_a[:, None] * diag)[:, :, None] * eye, g_a)
    cand = _clamp(th_a + step.reshape(-1, j, 3), c_a)
    return (cand, *objective(cand, pos, pm, w, kind, k, prior))


def _subset(prior: Prior | None, idx: slice | NDArray, b: int) -> Prior | None:
    """``prior`` for the problems ``idx`` of a batch of ``b`` (a prior of one broadcasts)."""
    if prior is None or prior.mean.shape[0] != b or b == 1:
        return prior
    return Prior(prior.mean[idx], prior.precision[idx])


def covariance(fisher: NDArray) -> NDArray:
    """Inverse Fisher information, batched; a singular one gives a huge (not infinite) covariance."""
    n = fisher.shape[-1]
    scale = np.maximum(np.einsum("...ii->...i", fisher).max(axis=-1), 1e-30)
    reg = fisher + (scale * 1e-12 + 1e-12)[..., None, None] * np.eye(n)
    return inv_batch(reg)


def inv_batch(a: NDArray) -> NDArray:
    """``np.linalg.inv(a)`` for symmetric a (B, n, n): by cofactors for n = 3 (a quarter of
    numpy's time on 3x3s), by numpy where the determinant is numerically zero or n is not 3."""
    if a.shape[-1] != 3 or a.ndim != 3:
        return np.linalg.inv(a)
    det, c = _cofactors3(a)
    out = np.empty_like(a)
    for (i, j), v in zip(_UPPER3, c):
        out[:, i, j] = out[:, j, i] = v / det
    bad = ~(np.abs(det) > 1e-13 * np.abs(a[:, 0, 0] * a[:, 1, 1] * a[:, 2, 2]))
    if np.any(bad):
        out[bad] = np.linalg.inv(a[bad])
    return out


# The upper triangle of a 3x3, in ``_cofactors3``'s order.
_UPPER3 = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))


def _cofactors3(a: NDArray) -> tuple[NDArray, tuple[NDArray, ...]]:
    """Determinants (B,) and cofactors (upper triangle, each (B,)) of symmetric 3x3s (B, 3, 3)."""
    a00, a01, a02, a11, a12, a22 = (a[:, i, j] for i, j in _UPPER3)
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    return a00 * c00 + a01 * c01 + a02 * c02, (c00, c01, c02, c11, c12, c22)


def solve_batch(a: NDArray, b: NDArray) -> NDArray:
    """``np.linalg.solve(a, b[..., None])[..., 0]`` for symmetric a (B, n, n), b (B, n): by
    cofactors for n = 3 (numpy's LAPACK call costs three times as much on 3x3s; the
    ``single_fit`` path solves the same way), by numpy where the determinant is numerically
    zero or n is not 3."""
    if a.shape[-1] != 3 or a.ndim != 3:
        return np.linalg.solve(a, b[..., None])[..., 0]
    det, (c00, c01, c02, c11, c12, c22) = _cofactors3(a)
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out = np.empty_like(b)
    out[:, 0] = c00 * b0 + c01 * b1 + c02 * b2
    out[:, 1] = c01 * b0 + c11 * b1 + c12 * b2
    out[:, 2] = c02 * b0 + c12 * b1 + c22 * b2
    out /= det[:, None]
    bad = ~(np.abs(det) > 1e-13 * np.abs(a[:, 0, 0] * a[:, 1, 1] * a[:, 2, 2]))
    if np.any(bad):
        out[bad] = np.linalg.solve(a[bad], b[bad][..., None])[..., 0]
    return out
