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
4. The range-strength ridge (``ridge_moment``): a small swarm measures the loss at its
   centroid well and its gradient and bearing poorly, so the posterior is a curved ridge
   (a far strong jammer explains the data almost as well as a near weak one) that the
   Laplace ellipse at the answer cuts short. Points along it (range x 0.5-4.5, bearing
   +-40 degrees) weighted by their likelihood add their second moment to the covariance,
   as the mirror image's does.
5. The region's scale (``models.estimator.region_scale``): the posterior's covariance times a
   factor learned by quantile regression on a calibration split (never the evaluation's
   cases) from what the estimator itself sees (its estimated range and spread, the loudest
   and mean P, the dispersion, the conflict, the prior's weight, the mirror and the ridge),
   fitted by ``python -m models.lab.posterior_calibration``.
6. The near blend (``near_blend``, per noise model where the calibration keeps one: windows
   of 20 packets): where the likelihood fit's own range is short the answer moves toward a
   fixed blend of the GCN's answer and the fit's (their errors there are nearly
   independent; the MAP leaned on the fit), and the region of step 5 is widened to hold
   itself about both the old and the moved answer (``holding_both``).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.estimator import region_scale
from models.estimator.likelihood import LN_P_MAX, LN_P_MIN, P_EPS, NoiseModel, Prior, covariance, fit, inv_batch, s_from_r_tau, solve_batch

# d2 at which the GCN's part of the prior has weight 1/2 (chi-square, 3 dof: 99.9% is 16.3).
CONFLICT_D2 = 16.0
# Degrees of freedom of the prior's Student-t tail: the GCN's covariance is widened by
# (nu + d2) / (nu + 3) where the likelihood fit lies d2 from it (the t distribution's
# scale-mixture weight; 1 at the typical d2 of 3), so a prior the data contradict pulls less.
PRIOR_T_NU = 4.0
# The GCN saw danger radii up to R_TAU_TRAINED_M (``models.lab.dataset.FlightConfig.r_tau_m``);
# its answers saturate below that, and an answer past SUPPORT_EDGE_M (m) loses its weight
# as a prior over SUPPORT_SOFTNESS_M (m): stronger jammers than training's read as ~35-40 m.
R_TAU_TRAINED_M = 40.0
SUPPORT_EDGE_M = 35.0
SUPPORT_SOFTNESS_M = 1.0
# Chi-square quantile for 2 degrees of freedom at 90%: the stated 90% region is d^2 <= this
# (``models.lab.crb`` re-exports it for the evaluation).
CHI2_2_90 = 4.605170185988091
# Largest quasi-likelihood dispersion (deviance / dof) the covariance is widened by.
DISPERSION_MAX = 100.0
# Levenberg-Marquardt iterations of the MAP fit at most (it starts close: ``map_start``);
# with 8 the batch and the one-snapshot fits agree to 1e-3 of a standard deviation (tested).
MAP_ITERS = 8
# Range factors of the points along the range-strength ridge (``ridge_images``): a far strong
# jammer and a near weak one explain a small swarm's losses alike.
RIDGE_FACTORS = (0.6, 1.0, 1.6, 2.5, 4.0)
# Bearings (degrees, about the swarm's centroid) of the ridge's points: a small swarm far from
# a jammer measures its bearing poorly too.
RIDGE_BEARINGS_DEG = (-30.0, 0.0, 30.0)
# The 90% region of a covariance estimated from d dof (the dispersion) is the F(2, d)
# quantile's, not chi-square's: the dispersion's excess over 1 is widened by
# 2 F(2, d; 0.9) / chi2(2; 0.9) (2.4 at d = 3, 1.2 at d = 13).
DISPERSION_F_CORRECTION = True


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


def dispersion(dev: NDArray, dof: NDArray | int) -> NDArray:
    """Quasi-likelihood scale (B,): the likelihood fit's deviance per degree of freedom, at
    least 1. Shadowing, a mis-specified strength law or correlated windows scatter the
    measurements beyond the noise model; every covariance from that likelihood is too
    narrow by this factor (its expected value is 1 where the model holds). Where it is above
    1 it is an estimate from ``dof`` degrees of freedom, and ``DISPERSION_F_CORRECTION``
    widens it to the F distribution's region."""
    d = np.maximum(np.asarray(dof, dtype=float), 1.0)
    excess = np.maximum(np.asarray(dev, dtype=float) / d - 1.0, 0.0)
    if DISPERSION_F_CORRECTION:
        excess = excess * d * (0.1 ** (-2.0 / d) - 1.0) / CHI2_2_90  # 2 F(2, d; 0.9) / chi2, closed form
    return np.minimum(1.0 + excess, DISPERSION_MAX)


def heavy_tail(cov: NDArray, d2: NDArray) -> NDArray:
    """The prior's covariance (B, 3, 3) widened by its Student-t weight at conflict ``d2`` (B,)."""
    return cov * np.maximum((PRIOR_T_NU + d2) / (PRIOR_T_NU + 3.0), 1.0)[:, None, None]


def conflict_d2(theta_ml: NDArray, cov_ml: NDArray, mean: NDArray, cov: NDArray) -> NDArray:
    """Prior-data conflict (B,): the likelihood fit's Mahalanobis distance from the prior."""
    d = theta_ml - mean
    return np.einsum("bi,bi->b", d, solve_batch(cov + cov_ml, d))


def prior_weight(d2: NDArray) -> NDArray:
    """Weight (B,) of the GCN's part of the prior: 1 without conflict, 0 with a strong one."""
    return 1.0 / (1.0 + np.exp(np.clip(0.5 * (d2 - CONFLICT_D2), -50.0, 50.0)))


def mixture(w: NDArray, th_a: NDArray, cov_a: NDArray, th_b: NDArray, cov_b: NDArray) -> tuple[NDArray, NDArray]:
    """Mean (B, 3) and covariance (B, 3, 3) of ``w`` N(th_a, cov_a) + (1 - w) N(th_b, cov_b)."""
    wa = w[:, None]
    mean = wa * th_a + (1.0 - wa) * th_b
    d = th_a - th_b
    spread = (w * (1.0 - w))[:, None, None] * d[:, :, None] * d[:, None, :]
    return mean, wa[..., None] * cov_a + (1.0 - wa[..., None]) * cov_b + spread


@dataclass
class Parts:
    """The posterior's parts for B snapshots, before the region's scale: the MAP fit and its
    Laplace covariance, the likelihood fit and its covariance (both widened by ``phi``), the
    GCN part's weight ``w``, the dispersion ``phi``, the conflict ``d2``, the centroids, the
    mirror image of the answer (its displacement (B, 3) and probability (B,), ``mirror_image``)
    and the measurements (``pos`` (B, N, 2), ``pm`` (B, N))."""

    th_map: NDArray
    cov_map: NDArray
    th_ml: NDArray
    cov_ml: NDArray
    w: NDArray
    phi: NDArray
    d2: NDArray
    centre: NDArray
    mirror: NDArray
    p_mirror: NDArray
    ridge: NDArray  # (B, 3, 3): the range-strength ridge's share of the second moment (``ridge_images``)
    pos: NDArray
    pm: NDArray
    th_gcn: NDArray | None = None  # (B, 3): the GCN's answer (the prior's mean)
    shift: NDArray | None = None  # (B, 3): how far ``near_blend`` moves the answer (``combine``)

    def raw(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """The answer (B, 3) before the near blend, the two parts' mixture covariance (B, 3, 3)
        before the scale, the range-strength ridge's second moment (B, 3, 3) and the mirror image's (B, 3, 3)."""
        mean, cov = mixture(self.w, self.th_map, self.cov_map, self.th_ml, self.cov_ml)
        d = self.mirror
        return mean, cov, self.ridge, self.p_mirror[:, None, None] * d[:, :, None] * d[:, None, :]

    def features(self, mean: NDArray, cov: NDArray) -> NDArray:
        """The region scale's inputs (``region_scale.features``) of this answer."""
        return region_scale.features(mean, cov, self.pos, self.pm, self.phi, self.w, self.d2, self.p_mirror,
                                     self.ridge)

    def combine(self, noise: NoiseModel) -> tuple[NDArray, NDArray]:
        """The answer (B, 3) and its stated covariance (B, 3, 3): ``stated_region`` of the two
        parts' mixture (scaled by ``region_scale``), the ridge's and the mirror image's moments;
        then the near blend's ``shift`` of the answer and ``holding_both`` of that region."""
        mean, cov, ridge, mirror = self.raw()
        scaled = region_scale.region(noise_key(noise), self.features(mean, cov), cov, ridge)
        stated = stated_region(self.w, scaled, self.cov_ml, ridge) + mirror
        if self.shift is None:
            return mean, stated
        return mean + self.shift, holding_both(stated, self.shift)


def holding_both(cov: NDArray, shift: NDArray) -> NDArray:
    """A covariance (B, 3, 3) whose 90 % region about the answer moved by ``shift`` (B, 3) holds
    the 90 % region of ``cov`` (B, 3, 3) about the answer before the move, whole (and so its
    position block's 2-D region holds the old one's): the Minkowski sum of that ellipsoid and
    the segment of the move, (1 + r) cov + (1 + 1/r) shift shift^T / q, r the move in units of
    the region's radius (sqrt(shift^T cov^-1 shift / q), q the chi-square quantile ``CHI2_2_90``),
    which widens the region by 1 + r each way and holds both ends of the move. So the near
    blend moves the answer and never narrows what the stated region covered."""
    r = np.sqrt(np.maximum(np.einsum("bi,bi->b", shift, solve_batch(cov, shift)), 0.0) / CHI2_2_90)
    moved = r > 1e-12
    rr = np.where(moved, r, 1.0)
    out = (1.0 + r)[:, None, None] * cov + ((1.0 + 1.0 / rr) / CHI2_2_90)[:, None, None] * shift[:, :, None] * shift[:, None, :]
    return np.where(moved[:, None, None], out, cov)


def stated_region(w: NDArray, scaled: NDArray, cov_ml: NDArray, ridge: NDArray) -> NDArray:
    """The stated covariance (B, 3, 3) before the mirror term: the learned region (``scaled``:
    the mixture scaled by ``region_scale``, plus the ridge) where the GCN's prior has weight,
    the likelihood's own (its dispersion-widened Laplace covariance ``cov_ml`` plus the
    ridge) where it has none, in the answer's proportions ``w`` (B,). The learned scale
    corrects a posterior that counts the measurements twice (the GCN saw them too); where
    the prior has no weight the answer is the likelihood fit's and counts them once, and
    the scale, linear in features that mostly describe the first case, widened those
    (a line of eight vehicles, whose conflict test drops the GCN: 98-100 % in the region
    within 60 m; 93-96 % with the likelihood's own; docs/ESTIMATOR.md)."""
    wb = w[:, None, None]
    return wb * scaled + (1.0 - wb) * (cov_ml + ridge)


def near_blend(th_map: NDArray, th_gcn: NDArray, th_ml: NDArray, centre: NDArray, key: str) -> NDArray:
    """The GCN part's answer (B, 3) after the near blend: the MAP ``th_map``, moved where the likelihood fit's own
    range from the swarm's centroid ``centre`` (B, 2) is small toward the fixed blend
    ``a th_gcn + (1 - a) th_ml`` of the GCN's answer and the likelihood fit's, by the gate
    1 / (1 + exp((range - r0) / width)) (``region_scale.blend``: a, r0, width per noise key,
    fitted on the calibration split by ``models.lab.posterior_calibration``; no blend where
    the calibration has none). Why: close to the jammer the two answers' errors are only
    0.3-0.4 correlated (windows of 20 packets, within 30 m), so their average is far better
    than either (0.69-0.75x least squares' median position error on four draws), while the
    MAP, weighting them by their Laplace precisions on a curved likelihood, lands by the fit
    (0.85-0.97x): no precision weighting tried (the double count's correction, a tempered
    likelihood, a stronger prior) came near the plain average there (docs/ESTIMATOR.md).
    The stated region is computed before the move and then widened to hold it whole
    (``holding_both``): the blend is a point estimate's rule, not a posterior's."""
    params = region_scale.blend(key)
    if params is None:
        return th_map
    a, r0, width = params
    rho = np.linalg.norm(th_ml[:, :2] - centre, axis=1)
    g = 1.0 / (1.0 + np.exp(np.clip((rho - r0) / width, -50.0, 50.0)))
    target = a * th_gcn + (1.0 - a) * th_ml
    return th_map + g[:, None] * (target - th_map)


def support_weight(r_tau_gcn_m: NDArray) -> NDArray:
    """Trust (B,) in a GCN answer by where its danger radius lies in the training range:
    near the top (``R_TAU_TRAINED_M``) the network saturates (a jammer of 40 m and one of
    80 m get the same answer), so there its prior says nothing it can be trusted for."""
    return 1.0 / (1.0 + np.exp(np.clip((np.asarray(r_tau_gcn_m) - SUPPORT_EDGE_M) / SUPPORT_SOFTNESS_M, -50.0, 50.0)))


def mirror_image(theta: NDArray, pos: NDArray, pm: NDArray, noise: NoiseModel, k: float, phi: NDArray,
                 prior_gap: Callable[[NDArray, NDArray], NDArray]) -> tuple[NDArray, NDArray]:
    """The answer's reflection across the swarm's main axis: (displacement (B, 3), its
    probability (B,)). A swarm in a line cannot tell its two sides apart; where the
    reflection explains the measurements about as well as the answer (the deviance gap plus
    ``prior_gap(answer, image)``, the prior's, over phi) it is about as likely, and the
    covariance about the answer must hold it too (its second moment about the answer). The
    reflection is a symmetry only as far as the swarm is a line: the probability is scaled
    by 1 - lambda_min / lambda_max of the swarm's scatter (0 for a round swarm, whose main
    axis means nothing)."""
    img, line = mirror_point(theta, pos)
    both = np.stack([theta, img], axis=1)  # (B, 2, 3)
    nll = nll_points(both, pos, pm, noise.weights(pm), noise.objective, k)
    return img - theta, mirror_probability(nll[:, 0], nll[:, 1], line, prior_gap(theta, img), phi)


def mirror_point(theta: NDArray, pos: NDArray) -> tuple[NDArray, NDArray]:
    """The reflection (B, 3) of answers ``theta`` across the swarm's main axis, and how much
    the swarm is a line (B,): 1 - lambda_min / lambda_max of its scatter."""
    c = pos.mean(axis=1)
    x = pos - c[:, None, :]
    val, vec = np.linalg.eigh(np.einsum("bni,bnj->bij", x, x))
    u = vec[:, :, -1]  # the main axis (largest eigenvalue)
    line = 1.0 - val[:, 0] / np.maximum(val[:, 1], 1e-300)  # 1 for a line, 0 for a round swarm
    r = theta[:, :2] - c
    img = theta.copy()
    img[:, :2] = c + 2.0 * np.sum(r * u, axis=1, keepdims=True) * u - r
    return img, line


def mirror_probability(nll_answer: NDArray, nll_image: NDArray, line: NDArray, prior_gap: NDArray,
                       phi: NDArray) -> NDArray:
    """``mirror_image``'s probability from the two nlls (B,) (the deviance gap is twice their gap)."""
    gap = (2.0 * (nll_image - nll_answer) + prior_gap) / phi
    return line / (1.0 + np.exp(np.clip(0.5 * gap, -50.0, 50.0)))


def ridge_points(theta: NDArray, centre: NDArray) -> NDArray:
    """Points (B, R, 3) along the range-strength ridge of answers ``theta`` (B, 3): the jammer
    moved along the line from the swarm's centroid ``centre`` (B, 2) to ``RIDGE_FACTORS`` times
    its range, its beta divided by the factor (the loss at the centroid unchanged)."""
    lam_g, ang_g = np.meshgrid(np.asarray(RIDGE_FACTORS), np.radians(RIDGE_BEARINGS_DEG), indexing="ij")
    keep = ~((lam_g == 1.0) & (ang_g == 0.0))  # the answer itself is not a ridge point
    lam, ang = lam_g[keep], ang_g[keep]
    c, sn = np.cos(ang), np.sin(ang)
    r = theta[:, None, :2] - centre[:, None, :]  # (B, 1, 2)
    rot = np.stack([c * r[..., 0] - sn * r[..., 1], sn * r[..., 0] + c * r[..., 1]], axis=-1)  # (B, R, 2)
    pts = np.empty((theta.shape[0], len(lam), 3))
    pts[:, :, :2] = centre[:, None, :] + lam[None, :, None] * rot
    pts[:, :, 2] = theta[:, None, 2] - np.log(lam)[None, :]
    return pts


def nll_points(pts: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float) -> NDArray:
    """The one-jammer negative log-likelihood (B, R) of R points (B, R, 3) each: the likelihood's
    ``objective`` without its gradient and information (a fifth of the cost)."""
    # coordinate by coordinate and in place (no (B, R, N, 2) temporary): half the time, the same values
    r = pos[:, None, :, 0] - pts[:, :, 0:1]  # (B, R, N)
    dy = pos[:, None, :, 1] - pts[:, :, 1:2]
    r *= r
    dy *= dy
    r += dy
    np.sqrt(r, out=r)
    np.maximum(r, 1e-6, out=r)
    # ln P directly (ln k - beta r, clipped as P is to [P_EPS, 1 - P_EPS]): one log fewer a point
    r *= -np.exp(pts[:, :, 2:3])
    r += math.log(max(k, P_EPS))
    lnp = np.clip(r, LN_P_MIN, LN_P_MAX, out=r)
    pm_, w_ = pm[:, None, :], w[:, None, :]
    if kind == "binomial":
        q = np.exp(lnp)
        np.negative(q, out=q)
        np.log1p(q, out=q)  # ln(1 - P)
        return -np.sum(w_ * (pm_ * lnp + (1.0 - pm_) * q), axis=-1)
    lres = np.log(np.maximum(pm_, P_EPS)) - lnp
    return 0.5 * np.sum(w_ * lres * lres, axis=-1)


def ridge_moment(theta: NDArray, pos: NDArray, pm: NDArray, noise: NoiseModel, k: float, phi: NDArray) -> NDArray:
    """The range-strength ridge's share (B, 3, 3) of the second moment about the answers
    ``theta`` (B, 3). A small swarm measures the loss at its centroid well and its gradient
    poorly, so a jammer farther and stronger (or nearer and weaker) along the line to the
    centroid explains it almost as well, and the posterior is a curved ridge that the Laplace
    ellipse at the answer cuts short. Each point of ``ridge_points`` gets the weight
    exp(-gap / 2) of its deviance gap over phi (the answer's own weight 1), and the covariance
    must hold them as it holds the mirror image. The prior's gap is left out on purpose: along
    this ridge the GCN is least to be trusted (it pulls far strong jammers to its mid range;
    counting a tenth of it took strong jammers beyond 60 m from 77 % to 52 % in the region)."""
    pts = ridge_points(theta, pos.mean(axis=1))
    both = np.concatenate([theta[:, None, :], pts], axis=1)  # (B, R + 1, 3)
    nll = nll_points(both, pos, pm, noise.weights(pm), noise.objective, k)
    return ridge_from_nll(theta, pts, nll[:, :1], nll[:, 1:], phi)


def ridge_from_nll(theta: NDArray, pts: NDArray, nll_answer: NDArray, nll_pts: NDArray, phi: NDArray) -> NDArray:
    """``ridge_moment`` from the nll of the answers (B, 1) and of their ridge points ``pts``
    (B, R, 3) (``nll_pts`` (B, R))."""
    gap = 2.0 * (nll_pts - nll_answer) / phi[:, None]  # deviance gaps
    e = np.exp(-0.5 * np.clip(gap, -50.0, 200.0))
    p = e / (1.0 + e.sum(axis=1, keepdims=True))
    d = pts - theta[:, None, :]
    return np.einsum("br,bri,brj->bij", p, d, d)


def make_parts(th_map: NDArray, cov_map: NDArray, th_ml: NDArray, cov_q: NDArray, d2: NDArray, phi: NDArray,
               prior: Prior, r_tau_gcn_m: NDArray, pos: NDArray, pm: NDArray, noise: NoiseModel, k: float) -> Parts:
    """``Parts`` from the fits: the GCN part's weight (conflict and training support), the mirror
    image of the mixture's answer under the mixture (``prior``: the GCN's, heavy-tailed) and the
    near blend's shift of the answer (``near_blend``, in the GCN part's share)."""
    w = prior_weight(d2) * support_weight(r_tau_gcn_m)
    shift = w[:, None] * (near_blend(th_map, prior.mean, th_ml, pos.mean(axis=1), noise_key(noise)) - th_map)
    mean = w[:, None] * th_map + (1.0 - w[:, None]) * th_ml

    def prior_gap(a: NDArray, b: NDArray) -> NDArray:
        return w * 2.0 * (prior.terms(b[:, None, :])[0] - prior.terms(a[:, None, :])[0])

    # the mirror image's and the ridge's likelihoods in one evaluation (the answer's is shared)
    img, line = mirror_point(mean, pos)
    pts = ridge_points(mean, pos.mean(axis=1))
    nll = nll_points(np.concatenate([mean[:, None, :], img[:, None, :], pts], axis=1), pos, pm, noise.weights(pm),
                     noise.objective, k)
    mirror, p_mirror = img - mean, mirror_probability(nll[:, 0], nll[:, 1], line, prior_gap(mean, img), phi)
    ridge = ridge_from_nll(mean, pts, nll[:, :1], nll[:, 2:], phi)
    return Parts(th_map, cov_map * phi[:, None, None], th_ml, cov_q, w, phi, d2, pos.mean(axis=1), mirror, p_mirror,
                 ridge, pos, pm, prior.mean, shift)


def map_start(mean: NDArray, precision: NDArray, theta_ml: NDArray, cov_ml: NDArray) -> NDArray:
    """Start (B, 3) of the MAP fit: the product of the prior (``precision``: its inverse
    covariance) and the likelihood fit's Gaussian approximation (the MAP itself where the
    likelihood is Gaussian in (x, y, s))."""
    p_a, p_b = precision, inv_batch(cov_ml)
    rhs = np.einsum("bij,bj->bi", p_a, mean) + np.einsum("bij,bj->bi", p_b, theta_ml)
    return solve_batch(p_a + p_b, rhs)


def map_batch(prior: Prior, theta_ml: NDArray, cov_ml: NDArray, pos: NDArray, pm: NDArray,
              noise: NoiseModel, k: float) -> tuple[NDArray, NDArray]:
    """The MAP fit (B, 3) under ``prior`` and its Laplace covariance."""
    start = map_start(prior.mean, prior.precision, theta_ml, cov_ml)
    th, _, fisher = fit(start[:, None, :], pos, pm, noise.weights(pm), noise.objective, k, iters=MAP_ITERS,
                        prior=prior)
    return th[:, 0, :], covariance(fisher)


def prepared(mean: NDArray, cov: NDArray, theta_ml: NDArray, cov_ml: NDArray, dev: NDArray,
             dof: NDArray | int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """(phi (B,), the likelihood fit's covariance widened by phi, the conflict d2 (B,), the
    heavy-tailed prior covariance): what the MAP fit needs, batch and one-snapshot paths alike.
    Dispersion is not conflict: d2 is measured with both covariances widened by phi."""
    phi = dispersion(dev, dof)
    cov_q = cov_ml * phi[:, None, None]
    d2 = conflict_d2(theta_ml, cov_q, mean, cov * phi[:, None, None])
    return phi, cov_q, d2, heavy_tail(cov, d2)


def parts_batch(mean: NDArray, cov: NDArray, theta_ml: NDArray, cov_ml: NDArray, dev: NDArray, pos: NDArray,
                pm: NDArray, noise: NoiseModel, k: float, r_tau_gcn_m: NDArray) -> Parts:
    """Every part of the posterior of B snapshots, before calibration (``dev``: the likelihood
    fit's deviance (B,); ``r_tau_gcn_m``: the GCN's danger radii (B,))."""
    phi, cov_q, d2, cov_t = prepared(mean, cov, theta_ml, cov_ml, dev, degrees_of_freedom(pm, noise))
    prior = Prior(mean, inv_batch(cov_t))
    th_map, cov_map = map_batch(prior, theta_ml, cov_q, pos, pm, noise, k)
    return make_parts(th_map, cov_map, theta_ml, cov_q, d2, phi, prior, r_tau_gcn_m, pos, pm, noise, k)


def degrees_of_freedom(pm: NDArray, noise: NoiseModel) -> NDArray:
    """Measurements the likelihood uses (B,), less the three parameters (at least 1)."""
    used = np.sum(noise.weights(pm) > 0, axis=-1)
    return np.maximum(used - 3, 1)
