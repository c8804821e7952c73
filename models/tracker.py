"""The estimator the GCS flies with: a sliding-window maximum-likelihood fit of all
vehicles' measurements over the last ``window_s`` seconds, warm-started every tick.

Each ``update(snapshot)`` appends the snapshot (any number of vehicles; vehicles may be
missing) and drops those older than ``window_s``. The fit uses the likelihood that matches
the radios (binomial windows when ``snapshot.window_packets`` is set, log-normal
otherwise), starts from the previous tick's answer and takes a few Levenberg-Marquardt
steps, so a tick costs well under the control period. Every ``reseed_every`` ticks it
also tries fresh seeds (the snapshot estimator's answer for the newest snapshot, which
the GCN seeds when its weights load, and a grid around the swarm) and keeps the best
likelihood on the whole window.

More than one jammer: every ``split_every`` ticks, while fewer than ``max_jammers`` are
tracked, it fits one more (seeded where the current model explains the newest
measurements worst) and keeps it when the likelihood gain passes a BIC test; it drops a
jammer when the model without it is as good. Jammers are reported most confident first
(smallest position covariance).

Uncertainty: the inverse Fisher information of the window at the answer, every tick.
Measurements are treated as independent; radios whose packet windows overlap in time
make them correlated, and ``info_scale`` (< 1) deflates the information to say so.

Nothing measurable (no loss anywhere in the window): the estimate is jammer-free with
``informative=False`` ("no known danger zone yet"); ``distance_bound_ratio`` says the
jammer is at least that many of its danger radii from every vehicle.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from models.baselines import start_grid, to_jammer
from models.likelihood import NoiseModel, covariance, fit, model_p, noise_for, objective
from models.snapshot import Estimate, Snapshot
from models.snapshot_estimator import SnapshotEstimator, distance_bound_ratio

# Bounds on memory: at most this many snapshots in the window whatever the tick rate.
MAX_TICKS = 1000
# BIC: an extra jammer (3 parameters) must lower 2*nll by 3 ln(M) plus this margin.
BIC_MARGIN = 10.0
# Seeds for an extra jammer that are fitted (after screening by their starting nll).
SPLIT_CANDIDATES = 4


@dataclass
class _Tick:
    t: float
    pos: NDArray[np.float64]
    pm: NDArray[np.float64]
    w: NDArray[np.float64]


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
    ) -> None:
        self.p_tau, self.k, self.comm_range_m = p_tau, k, comm_range_m
        self.window_s, self.max_jammers = window_s, max(1, max_jammers)
        self.lognormal_sigma, self.iters_per_tick = lognormal_sigma, iters_per_tick
        self.reseed_every, self.split_every, self.info_scale = reseed_every, split_every, info_scale
        self._use_gcn, self._gcn_weights = use_gcn, gcn_weights
        self._snap_est: SnapshotEstimator | None = None
        self.reset()

    def reset(self) -> None:
        """Forget every measurement and jammer."""
        self._ticks: deque[_Tick] = deque(maxlen=MAX_TICKS)
        self._theta: NDArray[np.float64] | None = None  # (J, 3)
        self._noise: NoiseModel | None = None
        self._count = 0
        self.distance_bound_ratio = 0.0

    @property
    def n_measurements(self) -> int:
        """Measurements in the window now."""
        return sum(len(t.pm) for t in self._ticks)

    def update(self, snapshot: Snapshot) -> Estimate:
        """Add one snapshot (its ``t`` in seconds) and return the current estimate."""
        noise = noise_for(snapshot.window_packets, self.lognormal_sigma)
        if self._noise != noise or (self._ticks and snapshot.t < self._ticks[-1].t - 1.0):
            self.reset()  # other radios, or the clock went back: a new flight
        self._noise = noise
        self._push(snapshot, noise)
        pos, pm, w = self._arrays()
        self.distance_bound_ratio = distance_bound_ratio(noise, self.p_tau, self.k)
        if pm.size == 0 or not np.any(pm > 0):
            self._theta = None
            return Estimate(jammers=[], informative=False)
        self._count += 1
        self._step(snapshot, pos, pm, w)
        return self._estimate(pos, pm, w)

    # -- window -----------------------------------------------------------------------
    def _push(self, snap: Snapshot, noise: NoiseModel) -> None:
        pm = np.asarray(snap.p, dtype=float).reshape(-1)
        pos = np.asarray(snap.positions, dtype=float).reshape(-1, 2)
        ok = np.isfinite(pm) & np.all(np.isfinite(pos), axis=1)
        self._ticks.append(_Tick(float(snap.t), pos[ok], pm[ok], noise.weights(pm[ok]) * self.info_scale))
        while self._ticks and self._ticks[0].t < snap.t - self.window_s:
            self._ticks.popleft()

    def _arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        pos = np.concatenate([t.pos for t in self._ticks])[None]
        pm = np.concatenate([t.pm for t in self._ticks])[None]
        w = np.concatenate([t.w for t in self._ticks])[None]
        return pos, pm, w

    # -- fitting ------------------------------------------------------------------------
    def _fit(self, theta: NDArray, pos: NDArray, pm: NDArray, w: NDArray, iters: int) -> tuple[NDArray, float]:
        """Fit J jammers from (S, J, 3) starts on the window; best of the starts."""
        s = theta.shape[0]
        rep = lambda a: np.repeat(a, s, axis=0)  # noqa: E731
        th, nll, _ = fit(theta, rep(pos), rep(pm), rep(w), self._noise.objective, self.k, iters=iters)
        best = int(np.argmin(nll))
        return th[best], float(nll[best])

    def _snapshot_seeds(self, snap: Snapshot) -> NDArray:
        """Single-jammer seeds (S, 3) from the newest snapshot alone."""
        pos = np.asarray(snap.positions, dtype=float)[None]
        pm = np.nan_to_num(np.asarray(snap.p, dtype=float))[None]
        if self._snap_est is None:
            self._snap_est = SnapshotEstimator(self._use_gcn, self.lognormal_sigma, self._gcn_weights)
        gcn = self._snap_est.gcn_seeds([snap]) if self._snap_est.has_gcn else None
        theta, _ = SnapshotEstimator.fit_arrays(pos, pm, self._noise, self.p_tau, self.k, gcn)
        grid = start_grid(pos, pm, self._noise.weights(pm), self.p_tau, self.k)[0, :9]
        return np.concatenate([theta, grid], axis=0)

    def _step(self, snap: Snapshot, pos: NDArray, pm: NDArray, w: NDArray) -> None:
        if self._theta is None:
            seeds = self._snapshot_seeds(snap)[:, None, :]
            self._theta, _ = self._fit(seeds, pos, pm, w, iters=15)
            return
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
        th, n2 = self._fit(np.concatenate(cands), pos, pm, w, iters=8)
        return (th, n2) if n2 < nll else (theta, nll)

    def _screen(self, cands: NDArray, pos: NDArray, pm: NDArray, w: NDArray, keep: int) -> NDArray:
        """The ``keep`` candidates (S, J, 3) with the lowest nll where they start."""
        s = cands.shape[0]
        rep = lambda a: np.repeat(a, s, axis=0)  # noqa: E731
        nll, _, _ = objective(cands, rep(pos), rep(pm), rep(w), self._noise.objective, self.k)
        return cands[np.argsort(nll)[:keep]]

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
        th, n2 = self._fit(self._screen(cands, pos, pm, w, SPLIT_CANDIDATES), pos, pm, w, iters=10)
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
        _, _, fisher = objective(self._theta[None], pos, pm, w, self._noise.objective, self.k)
        cov = covariance(fisher)[0]
        jams = []
        for j in range(self._theta.shape[0]):
            c = cov[3 * j : 3 * j + 3, 3 * j : 3 * j + 3]
            jams.append(to_jammer(self._theta[j], c, self.p_tau, self.k))
        jams.sort(key=lambda e: float(np.trace(e.cov_xy)))
        return Estimate(jammers=jams, informative=True)
