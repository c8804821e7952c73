"""The best estimate of one jammer from one snapshot: the estimator behind ``antijam estimate``.

How: the GCN's answer (when its shipped weights load) seeds a maximum-likelihood fit that
matches the measurement noise (binomial windows, or log-normal), together with a small
grid of starts around the swarm so a bad seed never traps it in a local minimum; the
answer with the best likelihood wins. Its uncertainty is the inverse Fisher information
at the answer (position covariance, and the danger radius's by the delta method).

Where no vehicle measured any loss, nothing can locate the jammer: the estimate lists
no jammer and has ``informative=False``; ``distance_bound_ratio`` then says how far the
jammer must be at least, in units of its own danger radius (95% confidence).

Seeds: the GCN is imported lazily (``models.gcn_estimator``); if it or its weights are
missing, the fit runs from the grid alone and is still the maximum-likelihood answer.
"""
from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.baselines import informative, maximum_likelihood, to_estimate
from models.likelihood import NoiseModel, noise_for, s_from_r_tau
from models.snapshot import Estimate, Snapshot

# Confidence of the distance bound when no loss was seen.
BOUND_CONFIDENCE = 0.95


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


def _load_gcn() -> Any | None:
    try:
        from models.gcn_estimator import GcnEstimator  # lazy: torch is slow to import
        return GcnEstimator.load()
    except Exception:  # no module, no weights, weights that do not fit: run without seeds
        return None


class SnapshotEstimator:
    """One-jammer estimates per snapshot; ``use_gcn=False`` skips the GCN seed."""

    def __init__(self, use_gcn: bool = True, lognormal_sigma: float = 0.1) -> None:
        self.lognormal_sigma = lognormal_sigma
        self._gcn = _load_gcn() if use_gcn else None

    @property
    def has_gcn(self) -> bool:
        """True when the GCN's weights loaded and seed every fit."""
        return self._gcn is not None

    def gcn_seeds(self, snapshots: list[Snapshot]) -> NDArray[np.float64] | None:
        """GCN answers as fit parameters (B, 1, 3), or None without a GCN."""
        if self._gcn is None:
            return None
        ests = self._gcn.estimate_batch(snapshots)
        rows = []
        for snap, est in zip(snapshots, ests):
            if est.jammers:
                j = est.jammers[0]
                rows.append([j.x, j.y, float(s_from_r_tau(max(j.r_tau_m, 0.5), snap.p_tau, snap.k))])
            else:
                c = snap.positions.mean(axis=0)
                rows.append([c[0], c[1], float(s_from_r_tau(20.0, snap.p_tau, snap.k))])
        return np.asarray(rows, dtype=float)[:, None, :]

    def estimate(self, snapshot: Snapshot) -> Estimate:
        """The estimate for one snapshot."""
        return self.estimate_batch([snapshot])[0]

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
            theta, cov = self.fit_arrays(pos, pm, noise_for(packets, self.lognormal_sigma), p_tau, k, self.gcn_seeds(snaps))
            inf = informative(pm)
            for row, i in enumerate(idx):
                out[i] = to_estimate(theta[row], cov[row], bool(inf[row]), p_tau, k)
        return [e for e in out if e is not None]

    @staticmethod
    def fit_arrays(
        pos: NDArray, pm: NDArray, noise: NoiseModel, p_tau: float, k: float, seeds: NDArray | None = None
    ) -> tuple[NDArray, NDArray]:
        """The fit on arrays (pos (B,N,2), pm (B,N)): theta (B, 3) and covariance (B, 3, 3)."""
        theta, cov, _ = maximum_likelihood(pos, pm, noise, p_tau, k, seeds=seeds, grid=True)
        return theta, cov
