"""The estimator the GCS flies with: a sliding-window maximum-a-posteriori fit of all
vehicles' measurements over the last ``window_s`` seconds, warm-started every tick.

Each ``update(snapshot)`` appends the snapshot (any number of vehicles; vehicles may be
missing) to a ``models.estimator.track_window.MeasurementWindow`` (at most ``max_measurements``
handed to the fit: old ticks are thinned, so a thousand vehicles cost about what a few
hundred do). The fit uses the likelihood that matches the radios (binomial windows
when ``snapshot.window_packets`` is set, log-normal otherwise), starts from the previous
tick's answer and takes a few Levenberg-Marquardt steps. Every ``reseed_every`` ticks
it also tries fresh seeds (the snapshot estimator's answer for a compact sub-swarm of
the newest snapshot, which the GCN seeds when its weights load, and a grid around it):
all are screened by one evaluation on the window and only the best two are fitted.

Strength prior: a danger radius is log-normal around ``r_tau_prior_m`` (median, m) with
``r_tau_prior_log_std``. Without it, one lost packet far from the jammer is "explained"
best by a tiny jammer sitting on the vehicle that lost it, with a tiny stated
uncertainty: the early-flight phantom. With it, weak data give a weak, wide answer.

The snapshot posterior as the first jammer's prior (with the GCN loaded): when a track
starts, and every ``reseed_every`` ticks until it is taken, the snapshot estimator's
posterior for the newest snapshot (the GCN's calibrated answer times that snapshot's
likelihood, ``models.estimator.gcn_posterior``) is computed; once it is in its Gaussian
regime (``SEED_PRIOR_MAX_STD_RANGE``) it becomes a Gaussian prior on (x, y, s) of the first
jammer in place of the strength prior (its precision halved: that snapshot is also in the
window), and the window's measurements are fused with it every tick. It is dropped for
good (back to the strength prior) once the tracked answer sits beyond
``SEED_PRIOR_CONFLICT_D2`` of it (the prior's Mahalanobis distance of the fit): the
flight's data say it was wrong.

More than one jammer: every ``split_every`` ticks, while fewer than ``max_jammers`` are
tracked, it fits one more (seeded where the current model explains the newest
measurements worst) and keeps it when the likelihood gain passes a BIC test; it drops a
jammer when the model without it is as good. Jammers are reported most confident first
(smallest position covariance).

Uncertainty: the Laplace covariance (inverse of Fisher information plus the prior's
precision) at the answer, every tick, widened where the data are too few for it to hold
(see ``_honest``). Measurements are treated as independent; radios whose packet
windows overlap in time make them correlated, and ``info_scale`` (< 1) deflates the
information to say so (the stub draws each 2 Hz measurement afresh: 1). A P the snapshot
says was measured at the same time, with the same value, as one the last snapshot carried
(``Snapshot.p_t``) is that measurement again, not a second one: it gets no weight (the GCS
ticks at 2 Hz and a vehicle reports JAM_P at 2 Hz, out of step and over a lossy link: a demo
flight of the sweep's scenario 1017 carried 21 % of its P twice, and counted each twice).

Nothing measurable (no loss anywhere in the window): the estimate is jammer-free with
``informative=False`` ("no known danger zone yet"); ``distance_bound_ratio`` says the
jammer is at least that many of its danger radii from every vehicle. ``informative``
also stays False until the window holds ``min_events`` measurements with loss.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from models.estimator.baselines import start_grid, to_jammer
from models.estimator.likelihood import NoiseModel, Prior, covariance, fit, model_p, noise_for, objective, s_from_r_tau
from models.estimator.posterior import importance_moments, log_posterior
from models.estimator import zone as zone_mod
from models.estimator.snapshot import Estimate, JammerEstimate, Snapshot
from models.estimator.snapshot_estimator import SnapshotEstimator, distance_bound_ratio
from models.estimator.track_window import MAX_MEASUREMENTS, MeasurementWindow

# BIC: an extra jammer (3 parameters) must lower 2*nll by 3 ln(M) plus this margin.
BIC_MARGIN = 10.0
# The zone fit (``models.estimator.zone``) is redone every this many ticks, kept in between.
ZONE_EVERY = 4
# Candidates (reseeds, extra-jammer seeds) fitted on the window after screening.
FIT_CANDIDATES = 2
# Seeds come from at most this many vehicles of the newest snapshot: the one that
# measured the most loss and its nearest neighbours (the GCN was trained on 3-16).
SEED_VEHICLES = 16
# The Laplace covariance holds while the position std is below this share of the range
# from the swarm to the jammer (the model's curvature is then negligible); beyond it
# the posterior is sampled (``models.estimator.posterior``).
LAPLACE_MAX_STD_RANGE = 0.05
# Importance samples per round, and rounds; the posterior is sampled every this many
# ticks, and in between its covariance is kept (the swarm closes in: it only shrinks).
POSTERIOR_SAMPLES, POSTERIOR_ROUNDS, POSTERIOR_EVERY = 192, 3, 4
# The Laplace covariance is widened by this factor: measured on ``sample_flights``
# (seeds 300-400, not the eval's), the stated 90% region held the truth 83-86% of the
# time with the plain inverse information (finite windows, a slightly lagging warm start).
LAPLACE_INFLATION = 1.3
# The snapshot posterior stops being the first jammer's prior once the window's
# likelihood-only answer lies beyond this Mahalanobis d2 from it (prior and data
# covariances together; chi-square, 3 dof: 99.9% is 16.3).
SEED_PRIOR_CONFLICT_D2 = 16.0
# The snapshot posterior's precision as the track's prior is scaled by this: the starting
# snapshot's measurements are also in the window for its first ``window_s``, so the
# posterior would count them twice.
SEED_PRIOR_WEIGHT = 0.5
# The snapshot posterior becomes the prior only once its position std is at most this share
# of its range (its Gaussian regime; measured on flights of seeds 300-302, not the
# evaluation's: taken at the first lost packet, far out, it was too sure of itself and the
# tracker's 90% region beyond 100 m held the truth 57% of the time instead of 83-86%).
SEED_PRIOR_MAX_STD_RANGE = 0.25


def sub_swarm(snap: Snapshot, n: int = SEED_VEHICLES) -> Snapshot:
    """The ``n`` vehicles nearest to the one with the highest measured P (all if fewer)."""
    if snap.n <= n:
        return snap
    p = np.nan_to_num(np.asarray(snap.p, dtype=float), nan=-1.0)
    d = np.linalg.norm(snap.positions - snap.positions[int(np.argmax(p))], axis=1)
    idx = np.sort(np.argpartition(d, n - 1)[:n])
    return replace(snap, positions=snap.positions[idx], velocities=snap.velocities[idx], p=snap.p[idx], dpdt=snap.dpdt[idx])


class Tracker:
    """Sliding-window jammer tracker (see module doc). Times in seconds, lengths in metres."""

    def __init__(
        self,
        p_tau: float = 0.5,
        k: float = 1.0,
        comm_range_m: float = 20.0,
        window_s: float = 30.0,
        max_jammers: int = 2,
        *,
        lognormal_sigma: float = 0.1,
        iters_per_tick: int = 3,
        reseed_every: int = 8,
        split_every: int = 8,
        info_scale: float = 1.0,
        use_gcn: bool = True,
        gcn_weights: str | None = None,
        r_tau_prior_m: float = 20.0,
        r_tau_prior_log_std: float = 0.8,
        min_events: int = 3,
        max_measurements: int = MAX_MEASUREMENTS,
        zone_model: bool = True,
    ) -> None:
        self.p_tau, self.k, self.comm_range_m = p_tau, k, comm_range_m
        self.window_s, self.max_jammers = window_s, max(1, max_jammers)
        self.lognormal_sigma, self.iters_per_tick = lognormal_sigma, iters_per_tick
        self.reseed_every, self.split_every, self.info_scale = reseed_every, split_every, info_scale
        self.r_tau_prior_m, self.r_tau_prior_log_std, self.min_events = r_tau_prior_m, r_tau_prior_log_std, min_events
        self._use_gcn, self._gcn_weights = use_gcn, gcn_weights
        self.zone_model = zone_model  # merge the model-free zone fit into a single jammer's estimate
        self._snap_est: SnapshotEstimator | None = None
        self._window = MeasurementWindow(window_s, max_measurements)
        self.reset()

    def reset(self) -> None:
        """Forget every measurement and jammer."""
        self._window.clear()
        self._last_p: set[tuple[float, float]] = set()  # (measurement time, P) of the last snapshot's P
        self._theta: NDArray[np.float64] | None = None  # (J, 3)
        self._noise: NoiseModel | None = None
        self._count = 0
        self._m = 0
        self._rng = np.random.default_rng(0)
        # (J, covariance about the fit) of the last posterior sampled: kept for POSTERIOR_EVERY ticks
        self._correction: tuple[int, NDArray] | None = None
        # the snapshot posterior as jammer 0's prior: (mean (3,), precision (3, 3)), or None;
        # taken once per track (a dropped one is not taken again)
        self._seed_prior: tuple[NDArray, NDArray] | None = None
        self._seed_prior_taken = False
        self.distance_bound_ratio = 0.0
        self._zone: zone_mod.ZoneFit | None = None

    @property
    def n_measurements(self) -> int:
        """Measurements the fit used on the last tick (the window, thinned)."""
        return self._m

    def update(self, snapshot: Snapshot) -> Estimate:
        """Add one snapshot (its ``t`` in seconds) and return the current estimate."""
        noise = noise_for(snapshot.window_packets, self.lognormal_sigma)
        last = self._window.last_t
        if self._noise != noise or (last is not None and snapshot.t < last - 1.0):
            self.reset()  # other radios, or the clock went back: a new flight
        self._noise = noise
        self._push(snapshot, noise)
        pos, pm, w = self._window.arrays()
        self._m = pm.shape[-1]
        self.distance_bound_ratio = distance_bound_ratio(noise, self.p_tau, self.k)
        if pm.size == 0 or not np.any(pm > 0):
            self._theta, self._seed_prior, self._seed_prior_taken = None, None, False
            self._zone = None
            return Estimate(jammers=[], informative=False)
        self._count += 1
        self._step(snapshot, pos, pm, w)
        return self._estimate(pos, pm, w)

    # -- window and prior -------------------------------------------------------------
    def _push(self, snap: Snapshot, noise: NoiseModel) -> None:
        pm = np.asarray(snap.p, dtype=float).reshape(-1)
        pos = np.asarray(snap.positions, dtype=float).reshape(-1, 2)
        ok = np.isfinite(pm) & np.all(np.isfinite(pos), axis=1)
        w = noise.weights(pm) * self.info_scale
        p_t = None if snap.p_t is None else np.asarray(snap.p_t, dtype=float).reshape(-1)
        if p_t is not None and p_t.shape == pm.shape:
            # the same measurement: the same time and the same value (vehicles may come and go between
            # ticks, so not by index; two vehicles' times alone may meet to the millisecond)
            known = (np.isfinite(p_t) & np.isfinite(pm)).tolist()
            pairs = list(zip(p_t.tolist(), pm.tolist()))
            again = np.array([k and tp in self._last_p for k, tp in zip(known, pairs)], dtype=bool)
            w = np.where(again, 0.0, w)  # counted last tick already
            self._last_p = {tp for k, tp in zip(known, pairs) if k}
        else:
            self._last_p = set()
        self._window.push(float(snap.t), pos[ok], pm[ok], w[ok])

    def _prior(self, j: int) -> Prior:
        """The prior for ``j`` jammers, shaped to broadcast over a batch: the snapshot
        posterior on jammer 0 while it holds, the strength prior (positions free) on the rest."""
        mean = np.zeros((1, 3 * j))
        prec = np.zeros((1, 3 * j, 3 * j))
        s0 = float(s_from_r_tau(self.r_tau_prior_m, self.p_tau, self.k))
        for i in range(j):
            mean[0, 3 * i + 2] = s0
            prec[0, 3 * i + 2, 3 * i + 2] = 1.0 / self.r_tau_prior_log_std**2
        if self._seed_prior is not None:
            mean[0, :3], prec[0, :3, :3] = self._seed_prior
        return Prior(mean, prec)

    def _start_prior(self, snap: Snapshot) -> NDArray | None:
        """The snapshot posterior of the newest snapshot's compact sub-swarm (vehicles that
        measured): its answer (3,), or None without the GCN. It becomes jammer 0's prior
        when it is in its Gaussian regime (``SEED_PRIOR_MAX_STD_RANGE``)."""
        assert self._snap_est is not None
        ok = np.isfinite(np.asarray(snap.p, dtype=float))
        sub = sub_swarm(replace(snap, positions=snap.positions[ok], velocities=snap.velocities[ok], p=snap.p[ok],
                                dpdt=snap.dpdt[ok]))
        if not self._snap_est.has_gcn or sub.n == 0 or not np.any(sub.p > 0) or not self.k > self.p_tau:
            return None
        theta, cov = self._snap_est.posterior_one(sub)
        rng_m = float(np.linalg.norm(theta[:2] - sub.positions.mean(axis=0)))
        if np.sqrt(np.max(np.linalg.eigvalsh(cov[:2, :2]))) <= SEED_PRIOR_MAX_STD_RANGE * rng_m:
            self._seed_prior, self._seed_prior_taken = (theta, SEED_PRIOR_WEIGHT * np.linalg.inv(cov)), True
        return theta

    def _check_prior(self, theta0: NDArray, fisher: NDArray) -> bool:
        """Drop jammer 0's snapshot prior once the window's data conflict with it: the
        likelihood-only answer (one Newton step from the fit ``theta0`` (3,) without the prior,
        from ``fisher`` (3J, 3J), the posterior's information) lies beyond
        ``SEED_PRIOR_CONFLICT_D2`` of the prior (d2 = e'Pe + (Pe)' C_data (Pe), e the fit's
        offset from the prior's mean, P its precision). True when it was dropped."""
        if self._seed_prior is None:
            return False
        mean, prec = self._seed_prior
        f_data = fisher[:3, :3] - prec
        f_data[2, 2] += 1.0 / self.r_tau_prior_log_std**2  # keep what the strength prior says
        pe = prec @ (theta0 - mean)
        d2 = float((theta0 - mean) @ pe + pe @ covariance(f_data[None])[0] @ pe)
        if d2 <= SEED_PRIOR_CONFLICT_D2:
            return False
        self._seed_prior = None
        return True

    # -- fitting ------------------------------------------------------------------------
    def _fit(self, theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, iters: int) -> tuple[NDArray, float]:
        """Fit J jammers from (S, J, 3) starts on the window (MAP); best of the starts."""
        s = theta.shape[0]
        rep = lambda a: np.repeat(a, s, axis=0)  # noqa: E731
        th, nll, _ = fit(theta, rep(pos), rep(pm), rep(w), self._noise.objective, self.k, iters=iters,
                         prior=self._prior(theta.shape[1]))
        best = int(np.argmin(nll))
        return th[best], float(nll[best])

    def _screen(self, cands: NDArray, pos: NDArray, pm: NDArray, w: NDArray, keep: int = FIT_CANDIDATES) -> NDArray:
        """The ``keep`` candidates (S, J, 3) with the lowest posterior nll where they start."""
        s = cands.shape[0]
        if s <= keep:
            return cands
        rep = lambda a: np.repeat(a, s, axis=0)  # noqa: E731
        nll, _, _ = objective(cands, rep(pos), rep(pm), rep(w), self._noise.objective, self.k, self._prior(cands.shape[1]))
        return cands[np.argsort(nll)[:keep]]

    def _snapshot_seeds(self, snap: Snapshot) -> NDArray:
        """Single-jammer seeds (S, 3) from a compact sub-swarm of the newest snapshot."""
        assert self._snap_est is not None
        sub = sub_swarm(snap)
        pos = np.asarray(sub.positions, dtype=float)[None]
        pm = np.nan_to_num(np.asarray(sub.p, dtype=float))[None]
        gcn = self._snap_est.gcn_seeds([sub]) if self._snap_est.has_gcn else None
        theta, _ = SnapshotEstimator.fit_arrays(pos, pm, self._noise, self.p_tau, self.k, gcn)
        grid = start_grid(pos, pm, self._noise.weights(pm), self.p_tau, self.k)[0, :9]
        parts = [theta] + ([gcn[0]] if gcn is not None else []) + [grid]
        return np.concatenate(parts, axis=0)

    def _step(self, snap: Snapshot, pos: NDArray, pm: NDArray, w: NDArray) -> None:
        if self._snap_est is None:
            self._snap_est = SnapshotEstimator(self._use_gcn, self.lognormal_sigma, self._gcn_weights)
        if self._theta is None:
            seeds = self._snapshot_seeds(snap)
            post = self._start_prior(snap)
            if post is not None:
                seeds = np.concatenate([post[None], seeds])
            self._theta, _ = self._fit(self._screen(seeds[:, None, :], pos, pm, w), pos, pm, w, iters=15)
            return
        if not self._seed_prior_taken and self._count % self.reseed_every == 0:
            self._start_prior(snap)
        theta, nll = self._fit(self._theta[None], pos, pm, w, self.iters_per_tick)
        if self._count % self.reseed_every == 0:
            theta, nll = self._reseed(snap, theta, nll, pos, pm, w)
        if self._count % self.split_every == self.split_every // 2:
            theta, nll = self._split_or_merge(snap, theta, nll, pos, pm, w)
        self._theta = theta

    def _reseed(self, snap: Snapshot, theta: NDArray, nll: float, pos, pm, w) -> tuple[NDArray, float]:
        """Try the newest snapshot's seeds in place of each tracked jammer in turn."""
        seeds = self._snapshot_seeds(snap)
        cands = []
        for j in range(theta.shape[0]):
            c = np.repeat(theta[None], len(seeds), axis=0)
            c[:, j, :] = seeds
            cands.append(c)
        th, n2 = self._fit(self._screen(np.concatenate(cands), pos, pm, w), pos, pm, w, iters=8)
        return (th, n2) if n2 < nll else (theta, nll)

    def _bic_penalty(self, m: int) -> float:
        return 0.5 * (3.0 * np.log(max(m, 2)) + BIC_MARGIN)

    def _split_or_merge(self, snap: Snapshot, theta: NDArray, nll: float, pos, pm, w) -> tuple[NDArray, float]:
        pen = self._bic_penalty(pm.shape[-1])
        if theta.shape[0] > 1:  # drop a jammer the data no longer need
            for j in range(theta.shape[0]):
                th, n2 = self._fit(np.delete(theta, j, axis=0)[None], pos, pm, w, iters=6)
                if n2 - nll < pen:
                    return th, n2
        if theta.shape[0] >= self.max_jammers:
            return theta, nll
        seeds = self._new_jammer_seeds(snap, theta)
        cands = np.concatenate([np.repeat(theta[None], len(seeds), axis=0), seeds[:, None, :]], axis=1)
        th, n2 = self._fit(self._screen(cands, pos, pm, w), pos, pm, w, iters=10)
        return (th, n2) if nll - n2 > pen else (theta, nll)

    def _new_jammer_seeds(self, snap: Snapshot, theta: NDArray) -> NDArray:
        """Seeds (S, 3) for one more jammer: the newest snapshot's own answer, and a grid
        around the vehicle whose measurement the current model explains worst."""
        seeds = self._snapshot_seeds(snap)
        pos = np.asarray(snap.positions, dtype=float)[None]
        pm = np.nan_to_num(np.asarray(snap.p, dtype=float))[None]
        w = self._noise.weights(pm)
        worst = int(np.argmax(pm[0] - model_p(theta[None], pos, self.k)[0][0]))
        around = start_grid(pos[:, worst : worst + 1], pm[:, worst : worst + 1], w[:, worst : worst + 1], self.p_tau, self.k)
        return np.concatenate([seeds[:1], around[0, 1:17]], axis=0)

    # -- output -------------------------------------------------------------------------
    def _estimate(self, pos: NDArray, pm: NDArray, w: NDArray) -> Estimate:
        assert self._theta is not None
        prior = self._prior(self._theta.shape[0])
        _, _, fisher = objective(self._theta[None], pos, pm, w, self._noise.objective, self.k, prior)
        if self._check_prior(self._theta[0], fisher[0]):
            prior = self._prior(self._theta.shape[0])
            _, _, fisher = objective(self._theta[None], pos, pm, w, self._noise.objective, self.k, prior)
        mean, cov = self._honest(self._theta, covariance(fisher)[0] * LAPLACE_INFLATION, pos, pm, w, prior)
        jams = []
        for j in range(self._theta.shape[0]):
            c = cov[3 * j : 3 * j + 3, 3 * j : 3 * j + 3]
            jams.append(to_jammer(mean[j], c, self.p_tau, self.k))
        if len(jams) == 1 and self.zone_model:
            jams[0] = self._with_zone(jams[0], pos, pm, w)
        jams.sort(key=lambda e: float(np.trace(e.cov_xy)))
        return Estimate(jammers=jams, informative=int(np.sum(pm > 0)) >= self.min_events)

    def _with_zone(self, paper: JammerEstimate, pos: NDArray, pm: NDArray, w: NDArray) -> JammerEstimate:
        """The one jammer's estimate merged with the model-free zone fit (``models.estimator.zone``),
        refitted every ``ZONE_EVERY`` ticks (warm-started) and kept in between."""
        kind = self._noise.objective
        if self._zone is None or self._count % ZONE_EVERY == 0:
            self._zone = zone_mod.fit_zone(pos[0], pm[0], w[0], kind, self.p_tau, np.array([paper.x, paper.y]),
                                           paper.r_tau_m, warm=self._zone)
        if self._zone is None:
            return paper
        nll, _, _ = objective(self._theta[None], pos, pm, w, kind, self.k)
        zone_nll = zone_mod.nll_on(self._zone, pos[0], pm[0], w[0], kind)  # the same window as the paper fit's
        return zone_mod.merge(paper, float(nll[0]), self._zone, self.p_tau, self.k, zone_nll)

    def _honest(self, theta: NDArray, cov: NDArray, pos: NDArray, pm: NDArray, w: NDArray,
                prior: Prior) -> tuple[NDArray, NDArray]:
        """The answer (J, 3) and its covariance (3J, 3J): the fit, with its (widened) Laplace
        covariance where that holds, else the sampled posterior's spread about the fit
        (sampled every ``POSTERIOR_EVERY`` ticks and kept in between)."""
        centre = pos[0].mean(axis=0)
        rng_m = np.linalg.norm(theta[:, :2] - centre, axis=1)
        std = np.sqrt([np.max(np.linalg.eigvalsh(cov[3 * j : 3 * j + 2, 3 * j : 3 * j + 2])) for j in range(len(theta))])
        j = theta.shape[0]
        if np.all(std <= LAPLACE_MAX_STD_RANGE * rng_m):
            self._correction = None
            return theta, cov
        corr = self._correction
        if corr is None or corr[0] != j or self._count % POSTERIOR_EVERY == 0:
            kind = self._noise.objective
            post = lambda x: log_posterior(x.reshape(-1, j, 3), pos, pm, w, kind, self.k, prior)  # noqa: E731
            mean, pcov, _ = importance_moments(theta.reshape(-1), cov, post, self._rng, POSTERIOR_SAMPLES, POSTERIOR_ROUNDS)
            shift = mean - theta.reshape(-1)
            # the region is centred on the fit: the posterior's spread about it
            corr = (j, pcov + np.outer(shift, shift))
            self._correction = corr
        return theta, corr[1]
