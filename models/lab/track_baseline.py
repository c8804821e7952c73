"""Least squares on ln P over a flight's sliding window: the classical baseline the tracker
is scored against on the same track (``antijam eval``'s "LS on ln P, track window" row).

Why: the tracker's edge over a snapshot estimator is mostly the window (60 snapshots
instead of one); comparing it with a snapshot least-squares fit would credit the GCN
prior and the likelihood with what the window does. This baseline sees exactly what the
tracker sees (a ``models.estimator.track_window.MeasurementWindow`` of the same length
and size budget) and fits it the classical way: weighted least squares on ln P
(``models.estimator.baselines``), no prior, warm-started from its last answer every
tick and refitted from the whole multi-start grid every ``regrid_every`` ticks (as the
tracker reseeds), keeping the better answer. Its covariance is the inverse Fisher
information of that fit.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models.estimator.baselines import log_weights, multistart_fit, start_grid
from models.estimator.likelihood import NoiseModel, covariance, fit
from models.estimator.snapshot import Snapshot
from models.estimator.track_window import MAX_MEASUREMENTS, MeasurementWindow

# Levenberg-Marquardt iterations of the warm-started fit per tick.
WARM_ITERS = 6


class TrackLeastSquares:
    """Least squares on ln P over the last ``window_s`` seconds of measurements (see module doc)."""

    def __init__(self, noise: NoiseModel, p_tau: float = 0.5, k: float = 1.0, window_s: float = 30.0,
                 regrid_every: int = 8, max_measurements: int = MAX_MEASUREMENTS) -> None:
        self.noise, self.p_tau, self.k, self.regrid_every = noise, p_tau, k, regrid_every
        self._window = MeasurementWindow(window_s, max_measurements)
        self._theta: NDArray | None = None  # (3,)
        self._count = 0

    def update(self, snap: Snapshot) -> tuple[NDArray, NDArray] | None:
        """Add one snapshot; the fit (theta (3,), cov (3, 3)), or None while nothing has a logarithm."""
        pm = np.asarray(snap.p, dtype=float).reshape(-1)
        pos = np.asarray(snap.positions, dtype=float).reshape(-1, 2)
        ok = np.isfinite(pm) & np.all(np.isfinite(pos), axis=1)
        self._window.push(float(snap.t), pos[ok], pm[ok], log_weights(pm[ok], self.noise))
        pos_w, pm_w, w = self._window.arrays()
        if not np.any(w > 0):
            self._theta = None
            return None
        self._count += 1
        best, nll, fisher = self._from_grid(pos_w, pm_w, w) if self._theta is None or self._count % self.regrid_every == 0 \
            else (None, np.inf, None)
        if self._theta is not None:
            th, n2, f2 = fit(self._theta[None, None], pos_w, pm_w, w, "loggauss", self.k, iters=WARM_ITERS)
            if best is None or n2[0] < nll:
                best, nll, fisher = th[0, 0], float(n2[0]), f2[0]
        assert best is not None and fisher is not None
        self._theta = best
        return best, covariance(fisher)

    def _from_grid(self, pos: NDArray, pm: NDArray, w: NDArray) -> tuple[NDArray, float, NDArray]:
        theta, nll, fisher = multistart_fit(pos, pm, w, "loggauss", start_grid(pos, pm, w, self.p_tau, self.k), self.k)
        return theta[0], float(nll[0]), fisher[0]
