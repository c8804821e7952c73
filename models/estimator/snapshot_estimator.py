"""The best estimate of one jammer from one snapshot: the estimator behind ``antijam estimate``.

How: the GCN's answer (when its shipped weights load) seeds a maximum-likelihood fit that
matches the measurement noise (binomial windows, or log-normal), together with a small
grid of starts around the swarm so a bad seed never traps it in a local minimum. The
answer is then the posterior of ``models.estimator.gcn_posterior``: the GCN's calibrated
answer as a prior times that likelihood (MAP), falling back on the likelihood fit where
the two conflict, with a calibrated covariance. Without the GCN it is the likelihood fit
and its inverse Fisher information.

Where no vehicle measured any loss, nothing can locate the jammer: the estimate lists
no jammer and has ``informative=False``; ``distance_bound_ratio`` then says how far the
jammer must be at least, in units of its own danger radius (95% confidence).

One snapshot (``estimate``, ``antijam estimate``'s path) takes a path without a batch axis:
the numpy copy of the network (``GcnEstimator.estimate_one``) and ``models.estimator.single_fit``,
the same algorithm as the batch fit on Python floats; its answer is the batch path's
(tested), in a sixth to a tenth of the time (docs/ESTIMATOR.md "Speed").

Seeds: the GCN is imported lazily (``models.estimator.gcn_estimator``); if it or its weights are
missing, the fit runs from the grid alone and is still the maximum-likelihood answer.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.estimator.baselines import informative, log_weights, maximum_likelihood, start_grid, to_estimate, weighted_centroid
from models.estimator.gcn_posterior import Parts, gcn_prior, parts_batch
from models.estimator.posterior_one import posterior_one
from models.estimator.likelihood import NoiseModel, deviance, deviance_at, noise_for, objective, s_from_r_tau
from models.estimator.single_fit import OneProblem, covariance_one, deviance_one, fit_one
from models.estimator.snapshot import Estimate, Snapshot

# Confidence of the distance bound when no loss was seen.
BOUND_CONFIDENCE = 0.95
# Seeded fits start close: this many Fisher-scoring iterations suffice.
SEEDED_ITERS = 6
# A seeded fit whose deviance exceeds this chi-square quantile is redone from every start.
DEVIANCE_QUANTILE = 0.99
# Starts (of ~45: the answer so far, the seeds, the weighted centroid, the grid) a refit
# fits, those with the lowest nll where they start.
REFIT_STARTS = 6
# Up to this many (problem, start) pairs the refit runs one by one on floats.
REFIT_ONE_BY_ONE = 64
# Farthest a seed is put along the GCN's uncertainty axis (m).
SEED_SPREAD_MAX_M = 60.0


def distance_bound_ratio(noise: NoiseModel, p_tau: float = 0.5, k: float = 1.0) -> float:
    """With no loss in a window, the jammer is at least this many danger radii away.

    A window of n packets with none lost says P < 1 - (1 - c)^(1/n) (about 3/n at
    c = 95%); ``P = k (P_tau/k)^(r / r_tau)`` then gives ``r / r_tau > ln(P_max/k) / ln(P_tau/k)``.
    Log-normal and exact measurements never read 0, so for them the ratio is 0 (no bound).
    """
    if noise.kind != "window":
        return 0.0
    p_max = 1.0 - (1.0 - BOUND_CONFIDENCE) ** (1.0 / noise.window_packets)
    return float(max(np.log(p_max / k) / np.log(p_tau / k), 0.0))


def _deviance_limit(n: int) -> float:
    """Chi-square quantile for n - 3 degrees of freedom (Wilson-Hilferty), at least 1 dof."""
    dof = max(n - 3, 1)
    z = 2.326  # standard normal 99% quantile
    return float(dof * (1 - 2 / (9 * dof) + z * math.sqrt(2 / (9 * dof))) ** 3)


def _load_gcn(weights: str | None = None) -> Any | None:
    try:
        from models.estimator.gcn_estimator import GcnEstimator  # lazy: torch is slow to import
        return GcnEstimator.load(weights)
    except Exception:  # no module, no weights, weights that do not fit: run without seeds
        return None


class SnapshotEstimator:
    """One-jammer estimates per snapshot; ``use_gcn=False`` skips the GCN seed; ``weights``
    names other GCN weights than the shipped ones (a folder or .pt file)."""

    def __init__(self, use_gcn: bool = True, lognormal_sigma: float = 0.1, weights: str | None = None) -> None:
        self.lognormal_sigma = lognormal_sigma
        self._gcn = _load_gcn(weights) if use_gcn else None

    @property
    def has_gcn(self) -> bool:
        """True when the GCN's weights loaded and seed every fit."""
        return self._gcn is not None

    def gcn_seeds(self, snapshots: list[Snapshot]) -> NDArray[np.float64] | None:
        """GCN-based seeds (B, S, 3) for snapshots of one size and noise, or None without a GCN."""
        if self._gcn is None or not snapshots:
            return None
        s0 = snapshots[0]
        if len(snapshots) == 1:  # the tracker's case: the numpy network, no torch
            g = self._gcn_one(s0)
            return spread_seeds(g.xy[None], g.cov_xy[None], np.array([g.r_tau_m]), s0.p_tau, s0.k)
        return self._gcn_answer(
            np.stack([s.positions for s in snapshots]), np.stack([s.velocities for s in snapshots]),
            np.stack([s.p for s in snapshots]), np.stack([s.dpdt for s in snapshots]),
            s0.window_packets, s0.comm_range_m, s0.p_tau, s0.k,
        )[0]

    def _gcn_one(self, s: Snapshot) -> Any:
        """The GCN's ``OneOutput`` for one snapshot (numpy network)."""
        assert self._gcn is not None
        return self._gcn.estimate_one(np.asarray(s.positions, dtype=float), np.asarray(s.velocities, dtype=float),
                                      np.asarray(s.p, dtype=float), np.asarray(s.dpdt, dtype=float),
                                      s.window_packets, s.comm_range_m, s.p_tau, s.k)

    def _gcn_answer(self, pos: NDArray, vel: NDArray, pm: NDArray, dpdt: NDArray, window_packets: int | None,
                    comm_range_m: float, p_tau: float, k: float) -> tuple[NDArray | None, Any]:
        """Seeds (B, 3, 3) (``spread_seeds``) and the GCN's ``BatchOutput``; (None, None) without a GCN."""
        if self._gcn is None:
            return None, None
        out = self._gcn.estimate_arrays(pos, vel, pm, dpdt, window_packets, comm_range_m, p_tau, k)
        return spread_seeds(out.xy, out.cov_xy, out.r_tau_m, p_tau, k), out

    def posterior_parts(
        self, pos: NDArray, vel: NDArray, pm: NDArray, dpdt: NDArray, noise: NoiseModel,
        p_tau: float = 0.5, k: float = 1.0, comm_range_m: float = 20.0,
    ) -> Parts | None:
        """The posterior's two parts before calibration (``models.estimator.gcn_posterior``);
        None without a GCN."""
        if self._gcn is None:
            return None
        packets = noise.window_packets if noise.kind == "window" else None
        out = self._gcn.estimate_arrays(pos, vel, pm, dpdt, packets, comm_range_m, p_tau, k)
        # each fit starts from the GCN's answer; the spread seeds are made only for the few refitted
        first = np.concatenate([out.xy, s_from_r_tau(np.maximum(out.r_tau_m, 0.5), p_tau, k)[:, None]], axis=1)
        spread = lambda bad: spread_seeds(out.xy[bad], out.cov_xy[bad], out.r_tau_m[bad], p_tau, k)  # noqa: E731
        theta, cov, dev = _fit_arrays(pos, pm, noise, p_tau, k, first[:, None, :], spread)
        mean, prior_cov = gcn_prior(out.xy, out.cov_xy, out.r_tau_m, out.r_tau_std_m, p_tau, k)
        return parts_batch(mean, prior_cov, theta, cov, dev, pos, pm, noise, k, out.r_tau_m)

    def estimate_arrays(
        self, pos: NDArray, vel: NDArray, pm: NDArray, dpdt: NDArray, noise: NoiseModel,
        p_tau: float = 0.5, k: float = 1.0, comm_range_m: float = 20.0,
    ) -> tuple[NDArray, NDArray]:
        """The fast path on arrays (pos (B,N,2), pm (B,N), ...): theta (B, 3) and covariance (B, 3, 3).

        With the GCN: the posterior (its answer as the prior, the likelihood fit from its
        seeds). Without: the likelihood fit from the grid."""
        parts = self.posterior_parts(pos, vel, pm, dpdt, noise, p_tau, k, comm_range_m)
        if parts is None:
            return self.fit_arrays(pos, pm, noise, p_tau, k, None)
        return parts.combine(noise)

    def estimate(self, snapshot: Snapshot) -> Estimate:
        """The estimate for one snapshot: ``estimate_batch([snapshot])[0]``, by the one-snapshot
        fast path (numpy network, ``fit_one``) when the GCN is loaded."""
        if self._gcn is None or snapshot.n == 0 or not snapshot.k > snapshot.p_tau:  # P_tau >= k: no danger radius
            return self.estimate_batch([snapshot])[0]
        theta, cov = self.posterior_one(snapshot)
        return to_estimate(theta, cov, bool(np.any(np.asarray(snapshot.p) > 0)), snapshot.p_tau, snapshot.k)

    def posterior_one(self, s: Snapshot) -> tuple[NDArray, NDArray]:
        """``estimate_arrays`` for one snapshot without a batch axis in the fits: theta (3,), cov (3, 3)."""
        pos, pm = np.asarray(s.positions, dtype=float), np.asarray(s.p, dtype=float)
        g = self._gcn_one(s)
        seed = np.array([g.xy[0], g.xy[1], math.log(math.log(s.k / s.p_tau) / max(g.r_tau_m, 0.5))])
        more = lambda: spread_seeds(g.xy[None], g.cov_xy[None], np.array([g.r_tau_m]), s.p_tau, s.k)  # noqa: E731
        noise = noise_for(s.window_packets, self.lognormal_sigma)
        w = noise.weights(pm)
        prob = OneProblem(pos, pm, w, noise.objective, s.k)  # one preparation for every fit and point
        th_ml, cov_ml, dev = _fit_seeded_one(pos, pm, noise, s.p_tau, s.k, seed, more, w, prob)
        r = max(g.r_tau_m, 0.5)
        prior_cov = np.zeros((3, 3))
        prior_cov[:2, :2] = g.cov_xy
        prior_cov[2, 2] = max(g.r_tau_std_m / r, 1e-3) ** 2
        return posterior_one(seed, prior_cov, g.r_tau_m, th_ml, cov_ml, dev, pos, pm, noise, s.k, prob)

    def estimate_batch(self, snapshots: list[Snapshot]) -> list[Estimate]:
        """Estimates for many snapshots; those sharing size and noise are fitted as one batch."""
        out: list[Estimate | None] = [None] * len(snapshots)
        groups: dict[tuple, list[int]] = {}
        for i, s in enumerate(snapshots):
            groups.setdefault((s.n, s.window_packets, s.p_tau, s.k), []).append(i)
        for (_, packets, p_tau, k), idx in groups.items():
            snaps = [snapshots[i] for i in idx]
            pos = np.stack([s.positions for s in snaps]).astype(float)
            pm = np.stack([s.p for s in snaps]).astype(float)
            vel = np.stack([s.velocities for s in snaps]).astype(float)
            dpdt = np.stack([s.dpdt for s in snaps]).astype(float)
            noise = noise_for(packets, self.lognormal_sigma)
            theta, cov = self.estimate_arrays(pos, vel, pm, dpdt, noise, p_tau, k, snaps[0].comm_range_m)
            inf = informative(pm)
            for row, i in enumerate(idx):
                out[i] = to_estimate(theta[row], cov[row], bool(inf[row]), p_tau, k)
        return [e for e in out if e is not None]

    @staticmethod
    def fit_arrays(
        pos: NDArray, pm: NDArray, noise: NoiseModel, p_tau: float, k: float, seeds: NDArray | None = None
    ) -> tuple[NDArray, NDArray]:
        """The likelihood fit from ``seeds`` (B, S, 3) plus the weighted centroid, or from the
        whole grid without seeds: theta (B, 3) and covariance (B, 3, 3)."""
        theta, cov, _ = _fit_arrays(pos, pm, noise, p_tau, k, seeds)
        return theta, cov


def _fit_arrays(pos: NDArray, pm: NDArray, noise: NoiseModel, p_tau: float, k: float,
                seeds: NDArray | None, spread: Callable[[NDArray], NDArray] | None = None,
                ) -> tuple[NDArray, NDArray, NDArray]:
    """``SnapshotEstimator.fit_arrays`` and the fit's deviance (B,). ``spread(bad)``, if given,
    makes the seeds (b, S, 3) of the problems ``bad`` (a mask) for their refit, and ``seeds``
    then holds only each problem's first (B, 1, 3)."""
    w = noise.weights(pm)
    if seeds is None:
        theta, cov, _ = maximum_likelihood(pos, pm, noise, p_tau, k, grid=True)
        return theta, cov, deviance(theta[:, None, :], pos, pm, w, noise.objective, k)
    every = (lambda bad: seeds[bad]) if spread is None else spread  # noqa: E731
    if pos.shape[0] == 1:
        th, cv, dev = _fit_seeded_one(pos[0], pm[0], noise, p_tau, k, seeds[0, 0], lambda: every(np.ones(1, bool)))
        return th[None], cv[None], np.array([dev])
    theta, cov, nll = maximum_likelihood(pos, pm, noise, p_tau, k, seeds=seeds[:, :1], grid=False, iters=SEEDED_ITERS)
    # A fit that explains the data badly may sit in a local minimum: redo those from
    # every start (the GCN's spread seeds, the weighted centroid and the grid).
    dev = deviance_at(nll, pm, w, noise.objective)
    bad = dev > _deviance_limit(pos.shape[1])
    if np.any(bad):
        theta[bad], cov[bad] = _refit_from_every_start(theta[bad], every(bad), pos[bad], pm[bad], noise, p_tau, k)
        dev[bad] = deviance(theta[bad][:, None, :], pos[bad], pm[bad], w[bad], noise.objective, k)
    return theta, cov, dev


def spread_seeds(xy: NDArray, cov_xy: NDArray, r_tau_m: NDArray, p_tau: float, k: float) -> NDArray[np.float64]:
    """Seeds (B, 3, 3) from the GCN's answers: xy (B, 2), cov_xy (B, 2, 2), r_tau (B,): the
    answer, and two points along its main uncertainty axis (1.5 sigma each side, at most
    ``SEED_SPREAD_MAX_M``), all with the answer's strength."""
    s = s_from_r_tau(np.maximum(r_tau_m, 0.5), p_tau, k)
    val, vec = np.linalg.eigh(cov_xy)  # ascending: last column is the main axis
    axis = vec[:, :, -1] * np.minimum(1.5 * np.sqrt(np.maximum(val[:, -1:], 0.0)), SEED_SPREAD_MAX_M)
    pts = np.stack([xy, xy + axis, xy - axis], axis=1)  # (B, 3, 2)
    return np.concatenate([pts, np.repeat(s[:, None, None], 3, axis=1)], axis=-1)


def _refit_from_every_start(theta: NDArray, seeds: NDArray, pos: NDArray, pm: NDArray, noise: NoiseModel,
                            p_tau: float, k: float) -> tuple[NDArray, NDArray]:
    """The multi-start fit of B problems (theta (B, 3) so far, seeds (B, S, 3)) from the answer
    so far, the seeds, the weighted centroid and the grid, screened: only the
    ``REFIT_STARTS`` starts with the lowest nll where they start are fitted (fitting all
    ~45 cost a sixth of a batch of 1,000 for the few bad fits in it). (theta, cov)."""
    wc, _ = weighted_centroid(pos, pm, noise, p_tau, k)
    starts = np.concatenate([theta[:, None, :], seeds, wc[:, None, :],
                             start_grid(pos, pm, log_weights(pm, noise), p_tau, k)], axis=1)
    b, n_s, _ = starts.shape
    w = noise.weights(pm)
    rep = lambda a: np.repeat(a, n_s, axis=0)  # noqa: E731
    nll, _, _ = objective(starts.reshape(b * n_s, 1, 3), rep(pos), rep(pm), rep(w), noise.objective, k)
    keep = np.argsort(nll.reshape(b, n_s), axis=1)[:, :REFIT_STARTS]
    best = np.take_along_axis(starts, keep[..., None], axis=1)
    if b * REFIT_STARTS > REFIT_ONE_BY_ONE:
        th, cov, _ = maximum_likelihood(pos, pm, noise, p_tau, k, seeds=best, grid=False)
        return th, cov
    # a handful of problems: the float path is faster than numpy's per-call overhead
    th, cov = np.empty((b, 3)), np.empty((b, 3, 3))
    for i in range(b):
        prob = OneProblem(pos[i], pm[i], w[i], noise.objective, k)  # prepared once for its starts
        fits = [fit_one(x, pos[i], pm[i], w[i], noise.objective, k, iters=25, problem=prob) for x in best[i]]
        t_i, _, f_i = min(fits, key=lambda f: f[1])
        th[i], cov[i] = t_i, covariance_one(f_i)
    return th, cov


def _fit_seeded_one(pos: NDArray, pm: NDArray, noise: NoiseModel, p_tau: float, k: float, seed: NDArray,
                    more_seeds: Callable[[], NDArray], w: NDArray | None = None,
                    prob: OneProblem | None = None) -> tuple[NDArray, NDArray, float]:
    """``fit_arrays`` for one problem (pos (N, 2), pm (N,)) from ``seed`` (3,): theta (3,), cov (3, 3)
    and the fit's deviance (``w``, ``prob``: the weights and the prepared problem, if made).

    ``more_seeds()`` gives the (1, S, 3) seeds of the rare refit from every start (a fit whose
    deviance says it explains the data badly), so they are only made when needed."""
    if w is None:
        w = noise.weights(pm)
    theta, nll, fisher = fit_one(seed, pos, pm, w, noise.objective, k, iters=SEEDED_ITERS, problem=prob)
    dev = deviance_one(nll, pm, w, noise.objective)
    if dev <= _deviance_limit(pos.shape[0]):
        return theta, covariance_one(fisher), dev
    th, cov = _refit_from_every_start(theta[None], more_seeds(), pos[None], pm[None], noise, p_tau, k)
    return th[0], cov[0], float(deviance(th[:, None, :], pos[None], pm[None], w[None], noise.objective, k)[0])
