"""The danger zone without the paper's formula (issue 19 item 2): a flexible, monotone radial
loss model fitted to the measurements, and the radius where it crosses P_tau.

Why: every other estimator assumes ``P = k A**r``. A real link's loss is a steep function of
its SINR: near zero until a vehicle is close, then 1 % to 50 % within ~20 m. An exponential
fitted to that cliff puts r_tau far too small (the issue's flights: 11 m against a true
19-27 m), exactly the mistake that jams vehicles.

The model: loss at distance d from a centre c is

    P(d) = p0 + (1 - p0) / (1 + (d / r50) ** kappa)

a logistic in ln d (the log-logistic) with unknown centre, midpoint r50 and steepness kappa,
over a loss floor p0. It is exactly the sinr world's nominal law where the jammer dominates
the noise (SINR_dB = const + 10 n log10 d, so kappa = 10 n / (width_db ln 10): 7.2 for the
stub's defaults), and it follows the paper's exponential closely over a factor of ~3 in
distance about r50 (kappa = beta r50). The floor is the far-field loss every link has
(noise, the GCS link's own range): the window's median loss, at most ``FLOOR_MAX``; and no
zone is fitted before ``MIN_EVENTS`` measurements show more than ``EVENT_P`` loss, so
far-field losses of 1-3 % on every vehicle are the floor, not a small zone near the swarm
(the issue's phantoms).

Fit: Levenberg-Marquardt on the measurements' likelihood (binomial packet windows, or
log-normal), parameters (cx, cy, ln r50, ln kappa), with weak priors on ln r50 and
ln kappa, from a few starts (the paper-model fit's centre and radius, kappa 2, 5, 10).
Uncertainty: the Laplace covariance, times the quasi-likelihood dispersion
phi = max(1, deviance / dof) (a model that fits badly states it), and r_tau's by the delta
method. ``ZoneFit.r_tau_upper_m`` is the one-sided 95 % bound a planner can trust.

``merge`` turns the paper-model estimate and the zone fit into one ``JammerEstimate`` (the
controller's type, unchanged): the paper fit's centre, the two models' radii averaged by
their likelihood, their disagreement in r_tau's spread, so that a small zone is claimed only when the measurements
rule the larger one out (the planner keeps r_tau + 2 sd clear, up to 40 m more).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from models.estimator.snapshot import JammerEstimate

FLOOR_MAX = 0.03  # the largest loss floor p0 the fit takes from the data
FLOOR_QUANTILE = 0.5  # the floor: the window's median loss (capped at FLOOR_MAX)
MIN_DISTANCE_M = 0.5
# Priors (median, ln sd): r50 around 25 m (a factor e^1.5 either way), kappa around 5
# (1.2-20 at two sd): weak, they only keep a window without a cliff in it from a degenerate fit.
R50_PRIOR_M, R50_PRIOR_LN_SD = 25.0, 1.5
KAPPA_PRIOR, KAPPA_PRIOR_LN_SD = 5.0, 0.7
KAPPA_STARTS = (2.0, 5.0, 10.0)
ITERS = 25
P_EPS = 1e-6
Z95 = 1.6448536269514722
# The zone fit is "bad" beyond this dispersion: then its upper bound is its radius.
PHI_BAD = 3.0
# Fewer measurements with loss above EVENT_P than this: no zone is fitted (far-field loss of
# a few per cent on every vehicle is the floor, not a zone).
MIN_EVENTS, EVENT_P = 3, 0.1


@dataclass
class ZoneFit:
    """The fitted zone: centre (m), r50 (m), steepness, floor, r_tau (m) and their uncertainty."""

    x: float
    y: float
    r50_m: float
    kappa: float
    floor: float
    r_tau_m: float
    r_tau_std_m: float
    cov: NDArray[np.float64]  # (4, 4) on (cx, cy, ln r50, ln kappa), dispersion included
    phi: float  # dispersion: deviance / dof, at least 1
    nll: float  # the likelihood's alone (no priors), for comparing with the paper model's

    @property
    def theta(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, math.log(self.r50_m), math.log(self.kappa)])

    @property
    def cov_xy(self) -> NDArray[np.float64]:
        return self.cov[:2, :2]

    @property
    def fits_badly(self) -> bool:
        return self.phi > PHI_BAD

    @property
    def r_tau_upper_m(self) -> float:
        """One-sided 95 % upper bound of r_tau (log-normal), the radius itself when the fit is bad
        is not enough: the bound then doubles the spread."""
        ln_sd = self.r_tau_std_m / max(self.r_tau_m, 1e-9)
        return self.r_tau_m * math.exp(Z95 * ln_sd * (2.0 if self.fits_badly else 1.0))


def zone_loss(theta: NDArray, pos: NDArray, floor: float) -> NDArray:
    """P (S, M) at positions (M, 2) for parameter rows theta (S, 4)."""
    d = np.maximum(np.linalg.norm(pos[None, :, :] - theta[:, None, :2], axis=-1), MIN_DISTANCE_M)
    z = np.exp(theta[:, 3:4]) * (np.log(d) - theta[:, 2:3])  # kappa (ln d - ln r50)
    core = 0.5 * (1.0 - np.tanh(0.5 * z))  # 1 / (1 + exp(z)) without overflow
    return np.clip(floor + (1.0 - floor) * core, P_EPS, 1.0 - P_EPS)


def _nll(p: NDArray, pm: NDArray, w: NDArray, kind: str) -> NDArray:
    if kind == "binomial":
        return -np.sum(w * (pm * np.log(p) + (1.0 - pm) * np.log1p(-p)), axis=-1)
    use = pm > 0
    r = np.where(use, np.log(np.maximum(pm, P_EPS)) - np.log(p), 0.0)
    return 0.5 * np.sum(w * use * r * r, axis=-1)


def _prior_nll(theta: NDArray) -> NDArray:
    a = (theta[..., 2] - math.log(R50_PRIOR_M)) / R50_PRIOR_LN_SD
    b = (theta[..., 3] - math.log(KAPPA_PRIOR)) / KAPPA_PRIOR_LN_SD
    return 0.5 * (a * a + b * b)


PRIOR_PRECISION = np.diag([0.0, 0.0, 1.0 / R50_PRIOR_LN_SD ** 2, 1.0 / KAPPA_PRIOR_LN_SD ** 2])


def _grad_fisher(theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str,
                 floor: float) -> tuple[NDArray, NDArray]:
    """Gradient (4,) and Fisher information (4, 4) of the negative log-posterior at theta (4,)
    (the model's Jacobian by central differences)."""
    h = np.array([0.05, 0.05, 1e-3, 1e-3])
    pts = np.concatenate([theta[None] + np.diag(h), theta[None] - np.diag(h), theta[None]])
    p = zone_loss(pts, pos, floor)
    jac = (p[:4] - p[4:8]) / (2.0 * h[:, None])  # (4, M) dP/dtheta
    p0 = p[8]
    if kind == "binomial":
        info_w = w / (p0 * (1.0 - p0))
        g = -np.sum(w * (pm - p0) / (p0 * (1.0 - p0)) * jac, axis=1)
    else:
        use = pm > 0
        jl = jac / p0  # d ln P
        info_w = w * use / (p0 * p0)
        r = np.where(use, np.log(np.maximum(pm, P_EPS)) - np.log(p0), 0.0)
        g = -np.sum(w * use * r * jl, axis=1)
    fisher = (jac * info_w) @ jac.T
    g = g + PRIOR_PRECISION @ (theta - np.array([0.0, 0.0, math.log(R50_PRIOR_M), math.log(KAPPA_PRIOR)]))
    return g, fisher + PRIOR_PRECISION


def _fit_from(theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str, floor: float) -> tuple[NDArray, float]:
    """Levenberg-Marquardt from ``theta`` (4,): the answer and its negative log-posterior."""
    def cost(t: NDArray) -> float:
        return float(_nll(zone_loss(t[None], pos, floor), pm, w, kind)[0] + _prior_nll(t))

    lam, c = 1e-3, cost(theta)
    for _ in range(ITERS):
        g, f = _grad_fisher(theta, pos, pm, w, kind, floor)
        while True:
            step = np.linalg.solve(f + lam * np.diag(np.diag(f) + 1e-9), -g)
            step[:2] = np.clip(step[:2], -50.0, 50.0)
            step[2:] = np.clip(step[2:], -1.0, 1.0)
            cand = theta + step
            cc = cost(cand)
            if cc <= c:
                theta, lam = cand, max(lam / 3.0, 1e-7)
                done = c - cc < 1e-7 * max(1.0, abs(c))
                c = cc
                break
            lam *= 4.0
            if lam > 1e8:
                return theta, c
        if done:
            break
    return theta, c


def nll_on(fit: ZoneFit, pos: NDArray, pm: NDArray, w: NDArray, kind: str) -> float:
    """The zone fit's negative log-likelihood on other measurements (the window of a later tick)."""
    p = zone_loss(fit.theta[None], np.asarray(pos, float).reshape(-1, 2), fit.floor)
    return float(_nll(p, np.asarray(pm, float).reshape(1, -1), np.asarray(w, float).reshape(1, -1), kind)[0])


def floor_of(pm: NDArray) -> float:
    """The loss floor p0: the measurements' median, at most ``FLOOR_MAX``."""
    return float(min(np.quantile(pm, FLOOR_QUANTILE), FLOOR_MAX)) if pm.size else 0.0


def fit_zone(pos: NDArray, pm: NDArray, w: NDArray, kind: str, p_tau: float,
             start_xy: NDArray, start_r_m: float, warm: ZoneFit | None = None) -> ZoneFit | None:
    """The zone fit on measurements pos (M, 2), pm (M,), weights w (M,) (packets, or 1/var(ln P))
    of likelihood ``kind`` ("binomial" or "loggauss"), from the centre ``start_xy`` and radius
    ``start_r_m`` (the paper-model fit's) with each of ``KAPPA_STARTS``, or, given ``warm`` (the
    last tick's fit), from it and the paper start with the middle kappa; None without
    ``MIN_EVENTS`` losses above the floor or where P_tau is under the floor."""
    pos, pm, w = np.asarray(pos, float).reshape(-1, 2), np.asarray(pm, float).reshape(-1), np.asarray(w, float).reshape(-1)
    floor = floor_of(pm)
    if int(np.sum(pm > max(EVENT_P, 2.0 * floor))) < MIN_EVENTS or not p_tau > floor:
        return None
    r0 = math.log(max(start_r_m, 2.0))
    best: tuple[NDArray, float] | None = None
    starts = [np.array([start_xy[0], start_xy[1], r0, math.log(kappa)]) for kappa in KAPPA_STARTS]
    if warm is not None:
        starts = [warm.theta, starts[len(starts) // 2]]
    for start in starts:
        t, c = _fit_from(start, pos, pm, w, kind, floor)
        if best is None or c < best[1]:
            best = (t, c)
    assert best is not None
    theta, c = best
    _, fisher = _grad_fisher(theta, pos, pm, w, kind, floor)
    nll = float(_nll(zone_loss(theta[None], pos, floor), pm, w, kind)[0])
    phi = _dispersion(nll, pm, w, kind, int(np.sum(w > 0)) - 4)
    cov = np.linalg.inv(fisher + 1e-9 * np.eye(4)) * phi
    level = (p_tau - floor) / (1.0 - floor)  # the core's value at the P_tau contour
    g = math.log((1.0 - level) / level)
    r50, kappa = math.exp(theta[2]), math.exp(theta[3])
    ln_r_tau = theta[2] + g / kappa
    grad = np.array([0.0, 0.0, 1.0, -g / kappa])
    sd_ln = math.sqrt(max(float(grad @ cov @ grad), 0.0))
    r_tau = math.exp(ln_r_tau)
    return ZoneFit(float(theta[0]), float(theta[1]), r50, kappa, floor, r_tau, min(r_tau * sd_ln, 1e6), cov, phi, nll)


def _dispersion(nll: float, pm: NDArray, w: NDArray, kind: str, dof: int) -> float:
    """deviance / dof, at least 1 (binomial deviance against the saturated model)."""
    dev = 2.0 * nll
    if kind == "binomial":
        q = np.clip(pm, P_EPS, 1.0 - P_EPS)
        dev -= 2.0 * float(-np.sum(w * (pm * np.log(q) + (1.0 - pm) * np.log1p(-q))))
    return max(dev / max(dof, 1), 1.0)


def merge(paper: JammerEstimate, paper_nll: float, zone: ZoneFit | None, p_tau: float, k: float = 1.0,
          zone_nll: float | None = None) -> JammerEstimate:
    """One ``JammerEstimate`` from the paper-model estimate (its likelihood's nll on the
    measurements, ``paper_nll``) and the zone fit (``zone_nll``: its nll on the same
    measurements, default its own fit's), averaged over the two models by their
    likelihood (Akaike weights: the zone's one more parameter counted).

    r_tau is the weighted mean of the two radii (the zone's 95 % upper bound where it fits
    badly) and its spread the mixture's: each model's own plus the two answers' difference,
    so where the measurements cannot tell a near small zone from a far large one (a swarm
    that has only seen the foot of the loss curve) the planner's margin holds both. The
    centre and its covariance stay the paper fit's (the tracker's, with its prior and
    sampled posterior; taking the zone's where it weighed more cost the paper world's
    flights accuracy: 0.56 m against 0.54 m, log-normal, within 60 m); the distance to the
    zone's centre goes into r_tau's spread, weighted like the radii."""
    if zone is None:
        return paper
    r_zone = zone.r_tau_upper_m if zone.fits_badly else zone.r_tau_m
    gap = ((zone.nll if zone_nll is None else zone_nll) + 4.0) - (paper_nll + 3.0)
    w_z = 1.0 / (1.0 + math.exp(min(max(gap, -50.0), 50.0)))
    w_p = 1.0 - w_z
    r = w_p * paper.r_tau_m + w_z * r_zone
    var = (w_p * (paper.r_tau_std_m ** 2 + (paper.r_tau_m - r) ** 2)
           + w_z * (zone.r_tau_std_m ** 2 + (r_zone - r) ** 2))
    dist = math.hypot(zone.x - paper.x, zone.y - paper.y)
    var += w_p * w_z * dist * dist
    a = float((p_tau / k) ** (1.0 / r)) if 0 < p_tau < k and r > 0 else paper.A
    return replace(paper, A=a, r_tau_m=float(r), r_tau_std_m=float(math.sqrt(var)))
