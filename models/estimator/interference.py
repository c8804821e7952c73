"""The jammer from the noise the vehicles' radios measure, before it costs packets. Pure numpy.

A jammer raises the noise a vehicle's telemetry radio measures long before its link loses
frames (RADIO_STATUS, ``gcs.fleet.radio``; docs/sources/radio-status.md). This estimator fits
that rise the way a radio engineer would, over a sliding window of the flight's readings
(position, noise, RSSI):

- **interference**: ``noise_i = 10 log10(N + 10**(I_i / 10))`` with ``I_i = P_j - 10 n log10 d_i``
  (dBm): one point jammer at unknown ``(x, y)`` with unknown power ``P_j`` and path-loss exponent
  ``n`` in ``[N_MIN, N_MAX]`` with a prior: the GCS signal's own exponent, measured, +-
  ``n_prior_std`` (one environment); ``N`` the noise floor, the smaller of ``noise_floor_dbm`` (the
  receiver's, a config value) and the quietest readings seen. Readings are averaged into
  ``cell_m`` cells. The cells' errors are not independent: shadowing is correlated over tens of
  metres, so the fit is generalised least squares with error covariance
  ``shadow_sigma_db**2 exp(-d / shadow_corr_m) + sigma_db**2 / count`` (without it a track's
  shadowing was fitted as a jammer 50 m to one side, claimed to +- 17 m). A grid over candidate
  positions, each at three exponents (``n0`` and ``n0 +- n_prior_std``, weighted by the prior),
  solves ``P_j`` for each; its profile likelihood is the position's posterior (mean,
  covariance: a Laplace approximation at the best fit claimed +- 25 m for a jammer 45 m off, the
  bearing from one track being a banana, not an ellipse), its scale the whitened residuals'
  upper 90 % bound (chi-square), at least ``MIN_SCALE`` (fixed at 1, never below the shadowing
  assumed, fits 2-5 m off claimed +- 12-25 m: docs/WORLDS.md), widened by how far the last
  ``RECENT_FITS`` fits' centres lie from this one; Levenberg-Marquardt refines the best cell on
  the full model;
- **signal**: the GCS's signal at the vehicle (RSSI less noise, ``gcs.fleet.radio``) fitted as
  log-distance from the GCS (``gcs_xy``);
- **failure SINR**: the SINR at which the link loses ``p_tau`` of its frames, *learned* from the
  (measured ratio, loss share over its frame count) pairs the flight sees, a logistic fitted by
  Fisher scoring with a prior (``FailureSinr``): the prior midpoint ``fail_sinr_prior_db`` is
  conservative (a radio's real figure is not known to the GCS). It is learned, and the zone
  traced, in terms of the RSSI-to-noise ratio ``rssi - noise = 10 log10(1 + SINR)``, which the
  radio measures directly: SINR from ``rssi - noise`` subtracts two noisy readings, and near
  the cliff (SINR ~6 dB) that was 2-6 dB low, so a flight learned a failure SINR of 2 dB for a
  6 dB radio and its zones came out too small. Learning may lower the failure point by at
  most ``max_learn_down_db`` under the prior: with noisy ratios, most pairs far above the cliff
  and vehicles jammed (silenced) at ``p_tau``, flights still drifted 2-3 dB low;
- **danger zone**: where the predicted SINR (signal less predicted interference and floor) falls
  below the failure SINR + ``margin_db``, traced along ``N_BEARINGS`` rays from the jammer; its
  ``r_tau`` is the farthest ray (the zone is not a circle: it reaches further beyond the jammer,
  where the GCS's signal is weaker). ``r_tau_std`` from ``N_SAMPLES`` draws of the grid
  posterior and of the failure SINR; ``r_tau_std_placed_m`` from the same draws at the failure
  SINR as it stands (how well the jammer itself is placed: the caution's test, ``gcs.control.caution``).

**Two jammers** (``_pair``): where the first leaves interference unexplained, a second is sought over
the same grid on the cells' noise less the first's (in mW), both are refined together, and the pair is
kept where the whitened residuals fall by ``PAIR_Z`` over their scale, each jammer is heard on its own
and they stand ``PAIR_APART_M`` apart; each one's posterior is then its grid's with the other's
interference taken out. One jammer fitted to two sat between them, neither zone right.

``sinr_margin_db``: the smallest margin of any vehicle's measured ratio (now) over the failure
point the zone is drawn at (``fail_point``): the caution's radio evidence (``gcs.control.caution``).

The estimate is informative only when the interference is measurably above the floor
(``min_excess_db``) over enough cells and the jammer is placed to ``max_pos_std_m`` (once shown,
until ``SHOWN_HOLD`` times that). ``CombinedEstimator`` merges it with the loss tracker's.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from models.estimator.snapshot import Estimate, JammerEstimate, Snapshot

N_MIN, N_MAX = 1.6, 4.0  # path-loss exponents a jammer's path may have
N_BEARINGS = 24
N_SAMPLES = 16  # draws for r_tau_std: the stated zone std jitters by 3 m a tick (median), 35 m (p90); 64 halve the p90, but
# ended radio cautions sooner, and sinr flights were jammed right after (docs/WORLDS.md, session 13)
MIN_SCALE = 0.25  # the whitened residual variance is taken as at least this (0.15 made 2 dB-shadowed fits 48 m off claim +- 29 m)
SCALE_Z = -1.2816  # ... and as the residuals' upper 90 % bound: rss over chi-square's 10 % quantile (docs/WORLDS.md)
N_GRID_K = (-1.0, 0.0, 1.0)  # the grid posterior's exponents: n0 + k n_prior_std
RECENT_FITS = 5  # fits whose centres' spread is uncertainty too
PAIR_Z = 30.0  # two jammers, not one, where the whitened residuals fall by this over their scale (4 more
# parameters: chi-square's 1e-5 tail is 25); a pair kept stays while they fall by half this
PAIR_CELLS = 4  # ... and each of the two is heard over the floor (min_excess_db) and the other in this many cells
PAIR_APART_M = 50.0  # ... this far apart: nearer, one jammer's shadowed lobes are not two jammers
SHOWN_HOLD = 1.5  # a jammer shown stays shown until its position std passes this multiple of the limit: a std
# jittering about the limit dropped it every few ticks, and each drop began a new caution (paper sweep, 1004)
CLIFF_PAIR_S = 3.0  # two readings this close in time (vehicle s) make a cliff point (``cliff_points``)
PAIR_S = 2.0  # the span of one (ratio, loss) pair: the loss window the GCS counts (gcs.fleet.loss RECENT_S)


@dataclass(frozen=True)
class InterferenceParams:
    noise_floor_dbm: float = -112.0  # receiver floor: -174 dBm/Hz over a ~250 kHz SiK channel + ~8 dB noise figure
    fail_sinr_prior_db: float = 10.0  # prior SINR of p_tau loss: FSK needs ~10 dB; a real radio's figure is unknown
    fail_sinr_prior_std_db: float = 3.0
    fail_width_prior_db: float = 2.0  # prior logistic width (dB)
    max_learn_down_db: float = 3.0  # learning lowers the failure point by at most this (dB)
    margin_db: float = 0.0  # the zone is where SINR is under the failure SINR + this: 0, where the link fails
    # (3 dB made every zone 1.3-2.2x the true contour, and flights ran out of time round them) ...
    cliff_db: float = 3.0  # ... and wherever a radio measured its ratio within this of the failure point is
    # inside it (``cliff_points``: a real contour is no circle, shadowing stretched one to 74 m on one side)
    min_excess_db: float = 6.0  # informative once cells measure interference this far above the floor
    min_cells: int = 8
    near_margin_db: float = 4.0
    near_pos_std_m: float = 60.0
    max_pos_std_m: float = 40.0  # ... and once the jammer is placed this well (m): a track's first readings
    # placed it 60-100 m wrong with a stated +- 50 m, and plans round such zones flew into the real one
    cell_m: float = 8.0
    window_s: float = 600.0  # readings kept (vehicle s): jammers stand still, and a slowed swarm that
    # kept only 90 s lost the readings that had placed the jammer
    sigma_db: float = 1.2  # measurement error of one reading (dB: the radio's, SiK's 0.5 dB steps)
    shadow_sigma_db: float = 2.5  # the jammer path's shadowing the fit expects (dB; Gudmundson: 2-4 outdoors)
    shadow_corr_m: float = 30.0  # ... correlated over this distance (m)
    search_m: float = 300.0  # the grid searches this far beyond the readings (m)
    grid_m: float = 15.0
    max_zone_m: float = 300.0
    gcs_xy: tuple[float, float] = (0.0, 0.0)  # the GCS antenna (home) in the local frame
    n_prior_std: float = 0.3  # the jammer's path-loss exponent: the GCS signal's, measured, +- this
    fresh_s: float = 3.0  # a vehicle's SINR older than this (vehicle s) is not its SINR now
    p_tau: float = 0.5


def rnr_db(sinr_db: float) -> float:
    """The RSSI-to-noise ratio (dB) a radio measures at ``sinr_db``: RSSI is signal plus noise."""
    return 10.0 * math.log10(1.0 + 10.0 ** (sinr_db / 10.0))


def _chi2_quantile(dof: int, z: float) -> float:
    """Chi-square's quantile at the standard normal's ``z`` (Wilson-Hilferty), at least 0.05 dof."""
    c = 2.0 / (9.0 * dof)
    return dof * max(1.0 - c + z * math.sqrt(c), 0.37) ** 3


def _db(mw: NDArray[np.float64]) -> NDArray[np.float64]:
    return 10.0 * np.log10(np.maximum(mw, 1e-30))


def _mw(db: Any) -> Any:
    return 10.0 ** (np.minimum(np.asarray(db, dtype=float), 300.0) / 10.0)


_JAC_STEPS = (0.05, 0.05, 0.01, 0.001)  # forward-difference steps of x, y (m), P (dBm) and n


def _distances(a: NDArray, b: NDArray) -> NDArray:
    """(len(a), len(b)) distances between points (rows of x, y): ``np.linalg.norm`` of the differences,
    the same numbers without its (len(a), len(b), 2) intermediate (the grid's cost, ~3x)."""
    dx = a[:, None, 0] - b[None, :, 0]
    dy = a[:, None, 1] - b[None, :, 1]
    return np.sqrt(dx * dx + dy * dy)


class FailureSinr:
    """The loss-vs-SINR logistic ``P = 1 / (1 + exp((s - mid) / w))`` learned from pairs, MAP with a prior."""

    def __init__(self, prior_mid_db: float, prior_std_db: float, prior_width_db: float) -> None:
        self.prior = (prior_mid_db, prior_std_db, math.log(prior_width_db))
        self.pairs: deque[tuple[float, float, float]] = deque(maxlen=2000)  # (sinr dB, lost, sent)
        self.mid, self.log_w = prior_mid_db, math.log(prior_width_db)
        self.cov = np.diag([prior_std_db ** 2, 0.5 ** 2])

    @property
    def width(self) -> float:
        return math.exp(self.log_w)

    def add(self, sinr_db: float, lost: float, sent: float) -> None:
        if math.isfinite(sinr_db) and sent > 0 and 0 <= lost <= sent:
            self.pairs.append((sinr_db, lost, sent))

    def fit(self, iters: int = 12) -> None:
        m0, sd0, lw0 = self.prior
        prec = np.diag([1.0 / sd0 ** 2, 1.0 / 0.5 ** 2])
        th = np.array([self.mid, self.log_w])
        if not self.pairs:
            self.mid, self.log_w, self.cov = m0, lw0, np.linalg.inv(prec)
            return
        s, k, n = (np.array(c) for c in zip(*self.pairs))
        for _ in range(iters):
            w = math.exp(th[1])
            z = np.clip((th[0] - s) / w, -40, 40)
            p = 1.0 / (1.0 + np.exp(-z))
            dz = np.stack([np.full_like(z, 1.0 / w), -z], axis=-1)  # dz/dmid, dz/dlog_w
            g = dz.T @ (k - n * p) - prec @ (th - np.array([m0, lw0]))
            fisher = (dz * (n * p * (1 - p))[:, None]).T @ dz + prec
            step = np.linalg.solve(fisher, g)
            th = th + np.clip(step, -3.0, 3.0)
            th[1] = min(max(th[1], math.log(0.3)), math.log(10.0))
            if np.max(np.abs(step)) < 1e-4:
                break
        self.mid, self.log_w, self.cov = float(th[0]), float(th[1]), np.linalg.inv(fisher)

    def at(self, p: float) -> float:
        """The SINR (dB) where the loss is ``p``."""
        return self.mid + self.width * math.log((1.0 - p) / p)


class InterferenceEstimator:
    """Sliding-window fit of the jammer's interference and its danger zone (module doc)."""

    def __init__(self, params: InterferenceParams = InterferenceParams()) -> None:
        self.q = params
        self.reset()

    def reset(self) -> None:
        q = self.q
        self.readings: deque[tuple[float, float, float, float, float]] = deque(maxlen=4000)  # t, x, y, noise, signal
        self.failure = FailureSinr(rnr_db(q.fail_sinr_prior_db), q.fail_sinr_prior_std_db, q.fail_width_prior_db)
        self._last_t: dict[int, float] = {}
        self._pair_t: dict[int, float] = {}
        self._sinr: dict[int, float] = {}  # newest measured SINR per vehicle index (dB)
        self._rnr: dict[int, deque[tuple[float, float]]] = {}  # (t, rssi - noise) per vehicle index
        self._ratios: deque[tuple[float, float, float, float, int]] = deque(maxlen=4000)  # t, x, y, rssi - noise, vehicle
        self._theta: NDArray[np.float64] | None = None
        self._pair_th: NDArray[np.float64] | None = None  # the two jammers of the last fit, where it had two
        self._recent: deque[list[tuple[float, float]]] = deque(maxlen=RECENT_FITS)  # the last fits' centres
        self._updates = 0
        self.floor_dbm = q.noise_floor_dbm
        self.sinr_margin_db = math.inf
        self.margins_xy = np.zeros((0, 4))  # each vehicle's position, own margin and its age (``Estimate.sinr_margins_xy``)
        self._n = -1  # vehicles in the last snapshot
        self.seen = False
        self.last_fit: JammerEstimate | None = None  # the newest fit, informative or not ...
        self.last_fits: list[JammerEstimate] = []  # ... and all its jammers (two, where a pair explains the cells)
        self._shown = False  # the last fit was informative (SHOWN_HOLD)

    # ---- ingest -------------------------------------------------------------------
    def _ingest(self, snap: Snapshot) -> None:
        if snap.noise_dbm is None or snap.radio_t is None:
            return
        rssi = snap.rssi_dbm if snap.rssi_dbm is not None else np.full(snap.n, np.nan)
        if snap.n != self._n:  # a vehicle lost or found: the per-vehicle state is kept by place in the snapshot
            for kept in (self._sinr, self._last_t, self._rnr, self._pair_t):
                kept.clear()
            self._n = snap.n
        margin = math.inf
        mine: dict[int, tuple[float, float]] = {}  # each vehicle's own margin and its reading's age (s)
        # the caution's margin is over the zone's failure point (learned, at most max_learn_down_db under the
        # prior: a paper world's gradual loss taught a broad curve whose midpoint wandered 5-12 dB); it was
        # the prior's while zones were drawn 3 dB further out (margin_db), and cautions held flights to the limit
        fail = self.fail_point()
        for i in range(snap.n):
            t_i = float(snap.radio_t[i])
            if math.isfinite(t_i) and i in self._sinr:
                mine[i] = (self._sinr[i] - fail, max(snap.t - t_i, 0.0))
            if math.isfinite(t_i) and snap.t - t_i <= self.q.fresh_s and i in self._sinr:
                margin = min(margin, self._sinr[i] - fail)
            t, noise = float(snap.radio_t[i]), float(snap.noise_dbm[i])
            if not (math.isfinite(t) and math.isfinite(noise)) or t <= self._last_t.get(i, -math.inf):
                continue
            self._last_t[i] = t
            self.seen = True
            r = float(rssi[i])
            sig = float(_db(_mw(r) - _mw(noise))) if math.isfinite(r) and r > noise + 0.5 else math.nan
            x, y = (float(v) for v in snap.positions[i])
            self.readings.append((t, x, y, noise, sig))
            if not math.isfinite(r):
                continue
            self._sinr[i] = r - noise  # the RSSI-to-noise ratio: what the radio measures, no subtraction
            margin = min(margin, r - noise - fail)
            mine[i] = (r - noise - fail, max(snap.t - t, 0.0))
            h = self._rnr.setdefault(i, deque(maxlen=16))
            h.append((t, r - noise))
            self._ratios.append((t, x, y, r - noise, i))
            if t - self._pair_t.get(i, -math.inf) >= PAIR_S and snap.window_packets:
                # the loss share is counted over the last PAIR_S: paired with the ratio over the same
                # span (the newest reading alone, nearer the jammer than the frames counted, taught a
                # failure point 3 dB low), in mW (an average of dB is not the power's)
                span = [v for tt, v in h if tt > t - PAIR_S - 0.5]
                self._pair_t[i] = t
                n = float(snap.window_packets)
                self.failure.add(float(_db(np.mean(_mw(np.array(span))))), float(snap.p[i]) * n, n)
        self.sinr_margin_db = margin
        self.margins_xy = np.array([[*snap.positions[i], m, age] for i, (m, age) in sorted(mine.items())],
                                   dtype=float).reshape(-1, 4)

    # ---- fit ----------------------------------------------------------------------
    def _cells(self, t_now: float) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Readings of the window averaged per cell: positions (m, 2), noise (m,) dBm, signal (m,), counts."""
        a = np.array([r for r in self.readings if r[0] >= t_now - self.q.window_s], dtype=float).reshape(-1, 5)
        if not len(a):
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0)
        key = np.floor(a[:, 1:3] / self.q.cell_m).astype(np.int64)
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        inv = inv.reshape(-1)
        m = len(cnt)
        pos = np.zeros((m, 2))
        np.add.at(pos, inv, a[:, 1:3])
        noise = np.zeros(m)
        np.add.at(noise, inv, a[:, 3])
        sig_ok = np.isfinite(a[:, 4])
        sig, sc = np.zeros(m), np.zeros(m)
        np.add.at(sig, inv[sig_ok], a[sig_ok, 4])
        np.add.at(sc, inv[sig_ok], 1.0)
        return pos / cnt[:, None], noise / cnt, np.where(sc > 0, sig / np.maximum(sc, 1), np.nan), cnt

    def _whitener(self, pos: NDArray, cnt: NDArray) -> NDArray:
        """``L^-1`` of the cells' error covariance (module doc): whitened residuals are ``W @ r``."""
        q = self.q
        d = _distances(pos, pos)
        cov = q.shadow_sigma_db ** 2 * np.exp(-d / q.shadow_corr_m) + np.diag(q.sigma_db ** 2 / np.maximum(cnt, 1))
        return np.linalg.inv(np.linalg.cholesky(cov))

    def _grid(self, pos: NDArray, noise: NDArray, floor_mw: float, n0: float, cnt: NDArray,
              around: NDArray | None = None) -> tuple[NDArray, NDArray, NDArray, NDArray, int]:
        """Candidates (C, 2) over a grid of positions (``search_m`` beyond the readings, or half that round
        ``around``), each at the exponents ``n0 + k n_prior_std`` (``N_GRID_K``): each one's P by least
        squares on the interference, its whitened residual sum of squares, its exponent (C,), and the
        cells used."""
        q = self.q
        use = noise > _db(floor_mw) + 3.0
        if use.sum() < 3:
            use = np.ones_like(noise, dtype=bool)
        y = _db(np.maximum(_mw(noise[use]) - floor_mw, floor_mw * 1e-3))
        p = pos[use]
        W = self._whitener(p, cnt[use])
        lo, hi = p.min(axis=0) - q.search_m, p.max(axis=0) + q.search_m
        if around is not None:
            lo, hi = around - q.search_m / 2.0, around + q.search_m / 2.0
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + 1e-9, q.grid_m), np.arange(lo[1], hi[1] + 1e-9, q.grid_m))
        xy = np.stack([gx.ravel(), gy.ravel()], axis=-1)
        L = 10.0 * np.log10(np.maximum(_distances(xy, p), 1.0))  # (C, m)
        u = W @ np.ones(len(y))
        wy, wl = W @ y, L @ W.T
        ns = sorted({min(max(n0 + k * q.n_prior_std, N_MIN), N_MAX) for k in N_GRID_K})
        v = np.concatenate([wy[None, :] + n * wl for n in ns])  # (C k, m): whitened y + n L, which is P times u
        P = v @ u / (u @ u)
        rss = ((v - P[:, None] * u[None, :]) ** 2).sum(axis=1)
        return np.tile(xy, (len(ns), 1)), P, rss, np.repeat(ns, len(xy)), len(y)

    @staticmethod
    def _scale(rss: float, dof: int) -> float:
        """The whitened residuals' variance: their upper 90 % bound (``SCALE_Z``), at least ``MIN_SCALE``."""
        return max(rss / _chi2_quantile(max(dof, 1), SCALE_Z), MIN_SCALE)

    def _weights(self, rss_c: NDArray, n_c: NDArray, m_used: int, n0: float) -> NDArray:
        """The grid's posterior weights (C,), summing to 1: the whitened residuals over their scale
        (``_scale``) and the exponent's prior."""
        scale = self._scale(float(rss_c.min()), m_used - 3)
        w = np.exp(-(rss_c - rss_c.min()) / (2.0 * scale) - 0.5 * ((n_c - n0) / self.q.n_prior_std) ** 2)
        return w / w.sum()

    @classmethod
    def _less(cls, noise: NDArray, th: NDArray, pos: NDArray, floor_mw: float) -> NDArray:
        """The cells' noise (dBm) with the interference of the jammer ``th`` (4,) taken out, in mW, down to the floor."""
        return _db(np.maximum(_mw(noise) - cls._interference_mw(th, pos)[:, 0], floor_mw))

    @staticmethod
    def _log_d(pos: NDArray, t: NDArray) -> NDArray:
        """log10 of each cell's distance to each jammer of ``t`` (K, 4), at least 1 m: (m, K)."""
        return np.log10(np.maximum(np.hypot(pos[:, None, 0] - t[None, :, 0], pos[:, None, 1] - t[None, :, 1]), 1.0))

    @staticmethod
    def _received_mw(t: NDArray, log_d: NDArray) -> NDArray:
        """Each jammer of ``t`` (K, 4) received at ``log_d`` (m, K): ``P - n 10 log10 d``, in mW."""
        return _mw(t[None, :, 2] - t[None, :, 3] * 10.0 * log_d)

    @classmethod
    def _interference_mw(cls, th: NDArray, pos: NDArray) -> NDArray:
        """Each jammer's interference (mW) at the cells: (m, K) for ``th`` (4K,), four parameters a jammer."""
        t = th.reshape(-1, 4)
        return cls._received_mw(t, cls._log_d(pos, t))

    @staticmethod
    def _noise_dbm(mw: NDArray, floor_mw: float) -> NDArray:
        """The noise (dBm) the cells measure: the floor and the jammers' interference ``mw`` (m, K)."""
        return _db(floor_mw + mw.sum(axis=1))

    @classmethod
    def _model(cls, th: NDArray, pos: NDArray, floor_mw: float) -> NDArray:
        """The noise (dBm) the cells would measure: the floor and every jammer of ``th`` (4K,), in mW."""
        return cls._noise_dbm(cls._interference_mw(th, pos), floor_mw)

    @classmethod
    def _jac(cls, th: NDArray, pos: NDArray, floor_mw: float) -> NDArray:
        """``_model``'s forward differences in each parameter of ``th`` (4K,): (m, 4K). A step moves one
        jammer, so only its column of ``_interference_mw`` is computed again (and its distances only
        when its position moved): the same numbers as ``_model`` at each stepped ``th``, at a third of
        the cost (the radio fit was 70 % of a flight's control tick)."""
        t = th.reshape(-1, 4)
        log_d = cls._log_d(pos, t)
        mw = cls._received_mw(t, log_d)
        f0 = cls._noise_dbm(mw, floor_mw)
        cols = []
        for k in range(len(t)):
            for j, h in enumerate(_JAC_STEPS):
                tk = t[k:k + 1].copy()
                tk[0, j] += h
                stepped = mw.copy()
                stepped[:, k:k + 1] = cls._received_mw(tk, log_d[:, k:k + 1] if j >= 2 else cls._log_d(pos, tk))
                cols.append((cls._noise_dbm(stepped, floor_mw) - f0) / h)
        return np.stack(cols, axis=-1)

    def _lm(self, th: NDArray, pos: NDArray, noise: NDArray, floor_mw: float, n0: float, W: NDArray,
            iters: int = 10) -> tuple[NDArray, float]:
        """Levenberg-Marquardt on the whitened cells, each jammer's exponent's prior as one more residual."""
        lam = 1e-2
        wp = 1.0 / self.q.n_prior_std
        k = len(th) // 4
        prior_rows = np.zeros((k, len(th)))
        prior_rows[np.arange(k), 4 * np.arange(k) + 3] = wp
        res = lambda t: np.append(W @ (noise - self._model(t, pos, floor_mw)), (n0 - t[3::4]) * wp)  # noqa: E731
        r = res(th)
        rss = float(r @ r)
        for _ in range(iters):
            J = np.vstack([W @ self._jac(th, pos, floor_mw), prior_rows])
            A = J.T @ J
            step = np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-9), J.T @ r)
            cand = th + step
            cand[3::4] = np.clip(cand[3::4], N_MIN, N_MAX)
            rc = res(cand)
            if float(rc @ rc) < rss:
                th, r, rss, lam = cand, rc, float(rc @ rc), lam * 0.3
                if np.max(np.abs(step)) < 1e-3:
                    break
            else:
                lam *= 10.0
        return th, rss

    def _pair(self, th1: NDArray, rss1: float, pos: NDArray, noise: NDArray, floor_mw: float, n0: float,
              W: NDArray, cnt: NDArray) -> NDArray | None:
        """Two jammers (8,), where two explain the cells better than one by more than chance (``PAIR_Z``),
        or None. The second is sought where the first leaves interference unexplained (the cells' noise
        less the first's, in mW, over the same grid), then both are refined together; a pair kept from the
        last fit stays while its gain is half that. One jammer fitted to two (paper sweep, seed 2, 2017:
        jammers 135 m apart) sat between them, neither zone right, and the swarm crept under a caution to
        the time limit."""
        q = self.q
        starts = [] if self._pair_th is None else [self._pair_th]
        rest = self._less(noise, th1, pos, floor_mw)
        if int((rest > _db(floor_mw) + q.min_excess_db).sum()) >= q.min_cells:
            cand, P, rss_c, n_c, m_used = self._grid(pos, rest, floor_mw, n0, cnt)
            b = int(np.argmax(self._weights(rss_c, n_c, m_used, n0)))
            starts.append(np.concatenate([th1, [cand[b, 0], cand[b, 1], P[b], n_c[b]]]))
        if not starts:
            return None
        th, rss2 = min((self._lm(s.copy(), pos, noise, floor_mw, n0, W) for s in starts), key=lambda f: f[1])
        scale = self._scale(rss2, len(noise) - 8)
        gain = (rss1 - rss2) / scale
        mw = self._interference_mw(th, pos)
        # each jammer must be heard on its own: above the floor by min_excess_db and over the other, in cells
        own = [int(((mw[:, k] > floor_mw * _mw(q.min_excess_db)) & (mw[:, k] > mw[:, 1 - k])).sum()) for k in (0, 1)]
        apart = math.dist(th[0:2], th[4:6])
        need = PAIR_Z * (0.5 if self._pair_th is not None else 1.0)
        if gain < need or min(own) < PAIR_CELLS or apart < PAIR_APART_M:
            self._pair_th = None
            return None
        self._pair_th = th
        return th

    # ---- zone ---------------------------------------------------------------------
    def _signal_fit(self, pos: NDArray, sig: NDArray) -> tuple[float, float]:
        """GCS signal ``a - b 10 log10(d)`` (dBm) at distance ``d`` from the GCS; b has a prior of 2.5 +- 1."""
        ok = np.isfinite(sig)
        L = 10.0 * np.log10(np.maximum(np.hypot(pos[ok, 0] - self.q.gcs_xy[0], pos[ok, 1] - self.q.gcs_xy[1]), 1.0))
        if ok.sum() < 2:
            return float(np.nanmean(sig)) if ok.any() else -60.0, 0.0
        X = np.stack([np.ones_like(L), -L], axis=-1)
        A = X.T @ X + np.diag([0.0, 1.0 / 1.0 ** 2]) * 1.0
        b = X.T @ sig[ok] + np.array([0.0, 2.5])
        a, slope = np.linalg.solve(A, b)
        return float(a), float(slope)

    def _radii(self, th: NDArray, sig_ab: tuple[float, float], threshold_db: Any, floor_mw: float) -> NDArray:
        """Outermost radius (m) of the zone along each bearing from the jammer at ``th`` (4,), or (D, 24)
        for D jammers ``th`` (D, 4) at thresholds (D,)."""
        one = th.ndim == 1
        th = np.atleast_2d(th)
        thr = np.broadcast_to(np.asarray(threshold_db, dtype=float), (len(th),))
        ang = np.linspace(0.0, 2 * math.pi, N_BEARINGS, endpoint=False)
        r = np.arange(1.0, self.q.max_zone_m + 1.0, 2.0)
        pts = th[:, None, None, :2] + r[None, None, :, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None, :, None, :]
        dg = np.maximum(np.hypot(pts[..., 0] - self.q.gcs_xy[0], pts[..., 1] - self.q.gcs_xy[1]), 1.0)
        s = sig_ab[0] - sig_ab[1] * 10.0 * np.log10(dg)  # (D, bearings, radii)
        i = _db(floor_mw + _mw(th[:, 2:3] - th[:, 3:4] * 10.0 * np.log10(r)[None, :]))[:, None, :]
        # the RSSI-to-noise ratio there, 10 log10(1 + SINR), under the threshold: SINR under 10^(thr/10) - 1
        sinr_thr = _db(np.maximum(_mw(thr) - 1.0, 1e-30))
        inside = s - i < sinr_thr[:, None, None]
        last = np.where(inside.any(axis=2), len(r) - 1 - np.argmax(inside[..., ::-1], axis=2), -1)
        out = np.where(last >= 0, r[np.maximum(last, 0)], 0.0)
        return out[0] if one else out

    def cliff_points(self, t_now: float) -> NDArray[np.float64]:
        """Where a vehicle's radio measured its ratio within ``cliff_db`` of the failure point (``fail_point``),
        over the window (M, 2) m: inside the danger zone by measurement. Loss on a real link's cliff climbs
        from 1 % to 50 % in a few metres, the ratio falls ~0.5 dB a metre there and readings come once a
        second: 3 dB is a few seconds at the caution's speeds (a reading or two at 5-10 m/s, which is why the
        margin slows the swarm before it). A reading counts where the same vehicle's reading before or after it
        (within ``CLIFF_PAIR_S``) is under the line too: one reading is off by 1.4 dB (rssi and noise, 1 dB
        each), and over a flight's thousands of readings, single readings 3 dB low put cliff points 100-150 m
        from a jammer whose contour was 27-49 m (sinr sweep, seed 1, scenario 1004: a zone grown to 133 m).
        Two in a row lag a vehicle flying in by one reading (its radio caution speed for a second: 0.3-5 m)."""
        if not self._ratios:
            return np.zeros((0, 2))
        a = np.array(self._ratios)
        a = a[a[:, 0] >= t_now - self.q.window_s]
        a = a[np.lexsort((a[:, 0], a[:, 4]))]  # by vehicle, then time
        low = a[:, 3] < self.fail_point() + self.q.cliff_db
        pair = low[1:] & low[:-1] & (a[1:, 4] == a[:-1, 4]) & (a[1:, 0] - a[:-1, 0] <= CLIFF_PAIR_S)
        keep = np.zeros(len(a), dtype=bool)
        keep[1:] |= pair
        keep[:-1] |= pair
        return a[keep, 1:3]

    def fail_point(self) -> float:
        """The ratio (dB) at which the link loses ``p_tau``: learned, but at most ``max_learn_down_db``
        under the prior's (module doc)."""
        return max(self.failure.at(self.q.p_tau), self._fail_floor())

    def _fail_floor(self) -> float:
        """The lowest failure point learning may reach (dB): ``max_learn_down_db`` under the prior's."""
        return self.failure.prior[0] - self.q.max_learn_down_db

    def fail_draws(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        """``n`` draws of the failure point (dB): the learned point with its uncertainty, each held at the
        floor as ``fail_point`` is. Drawn about the stated point with the fit's variance, a fit the floor
        holds (a paper world's loss fits the logistic at its widest, its midpoint tens of dB under the
        floor, with a wide variance) put half its draws above the floor, where no pair puts the point, and
        its zones' std doubled (paper sweep, seed 1, 1004: +- 22-29 m against +- 12-13 m placed; zones
        95-100 m round a 40 m jammer)."""
        sd = math.sqrt(max(float(self.failure.cov[0, 0]), 0.0))
        return np.maximum(self.failure.at(self.q.p_tau) + rng.normal(0.0, sd, n), self._fail_floor())

    def update(self, snap: Snapshot) -> Estimate:
        self._ingest(snap)
        q = self.q
        pos, noise, sig, cnt = self._cells(snap.t)
        if len(noise) >= q.min_cells:
            self.floor_dbm = min(q.noise_floor_dbm, float(np.min(noise)))
        floor_mw = float(_mw(self.floor_dbm))
        excess = (noise - self.floor_dbm) >= q.min_excess_db
        if len(noise) < q.min_cells or excess.sum() < q.min_cells:
            self._shown = False
            return Estimate([], informative=False)
        self._updates += 1
        sig_ab = self._signal_fit(pos, sig)
        n0 = min(max(sig_ab[1], N_MIN), N_MAX) if np.isfinite(sig).sum() >= q.min_cells else 2.5
        W = self._whitener(pos, cnt)
        # the position's posterior over the grid (the profile likelihood, P solved per cell): honest
        # where the Laplace approximation is not (readings along one track leave the bearing to the
        # jammer loose, a banana round the swarm, not an ellipse)
        # the exponent is not known either (the GCS signal's, +- n_prior_std): a jammer nearer with a steeper
        # fall-off fits a track's readings as well as one further off, so the posterior is over (position, n)
        # on three exponents, weighted by the prior (fixed at n0, a wrong n placed the jammer 20-40 m off, +- 9 m)
        cand, P, rss_c, n_c, m_used = self._grid(pos, noise, floor_mw, n0, cnt)
        # the residuals say how much shadowing there is: 0-3 dB in the worlds flown, the whitening assumes
        # shadow_sigma_db; a scale under 1 (down to MIN_SCALE) sharpens the posterior where it is less
        w = self._weights(rss_c, n_c, m_used, n0)
        b = int(np.argmax(w))
        starts = [np.array([cand[b, 0], cand[b, 1], P[b], n_c[b]])] + ([] if self._theta is None else [self._theta])
        th, rss1 = min((self._lm(s.copy(), pos, noise, floor_mw, n0, W) for s in starts), key=lambda f: f[1])
        self._theta = th
        pair = self._pair(th, rss1, pos, noise, floor_mw, n0, W, cnt)
        fits = [th] if pair is None else [pair[:4], pair[4:]]
        recent = list(self._recent)
        self._recent.append([(float(t[0]), float(t[1])) for t in fits])
        self.failure.fit()
        # the zone's edge: the failure point and the margin (its uncertainty is in r_tau_std; adding one
        # standard deviation too made 90 m zones of 30 m jammers, and flights ran out of time round them)
        thr = self.fail_point() + q.margin_db
        rng = np.random.default_rng(self._updates)
        found = []
        for k, t in enumerate(fits):
            if pair is not None:  # each jammer's posterior with the other's interference taken out
                rest = self._less(noise, fits[1 - k], pos, floor_mw)
                cand, P, rss_c, n_c, m_used = self._grid(pos, rest, floor_mw, n0, cnt, around=t[:2])
                w = self._weights(rss_c, n_c, m_used, n0)
            # ... and the last fits' centres: a fit that moved by tens of metres a tick ago is not known better than
            # that (a posterior sharpened on a wrong mode claimed +- 8 m 40 m off; the mode before it was elsewhere)
            moved = float(np.median([min(math.dist(c, (t[0], t[1])) for c in r) for r in recent + [[(t[0], t[1])]]]))
            found.append(self._jammer(t, cand, P, n_c, w, moved, sig_ab, thr, floor_mw, rng))
        self.last_fit, self.last_fits = found[0], found
        # a vehicle at the cliff (its ratio within near_margin_db of the failure point) gets the fit as it is,
        # up to near_pos_std_m: a wide zone to keep out of beats none (swarms crept into the cliff waiting)
        near = self.sinr_margin_db < q.near_margin_db
        limit = (q.near_pos_std_m if near else q.max_pos_std_m) * (SHOWN_HOLD if self._shown else 1.0)
        shown = [f for f in found if f.pos_std_m <= limit]
        self._shown = bool(shown)
        return Estimate(shown, informative=bool(shown))

    def _jammer(self, th: NDArray, cand: NDArray, P: NDArray, n_c: NDArray, w: NDArray, moved: float,
                sig_ab: tuple[float, float], thr: float, floor_mw: float, rng: np.random.Generator) -> JammerEstimate:
        """The jammer at ``th`` (4,) with its grid posterior (``cand``, ``P``, ``n_c`` weighted ``w``): its
        position's covariance and its zone, whose std is from draws of that posterior and the failure SINR."""
        q = self.q
        mean = w @ cand
        dev = cand - mean
        cov = (dev * w[:, None]).T @ dev + np.eye(2) * (q.grid_m ** 2 / 12.0 + float(np.sum((th[:2] - mean) ** 2)) + moved ** 2)
        r_hat = float(self._radii(th, sig_ab, thr, floor_mw).max())
        pick = rng.choice(len(w), size=N_SAMPLES, p=w)
        draws = np.stack([cand[pick, 0], cand[pick, 1], P[pick], n_c[pick]], axis=-1)
        # each draw's zone edge as ``thr`` is the stated one's: its failure point and the margin
        rays = self._radii(draws, sig_ab, self.fail_draws(rng, N_SAMPLES) + q.margin_db, floor_mw)  # (N_SAMPLES, bearings)
        rs = rays.max(axis=1)
        r_std = float(math.hypot(np.std(rs), np.mean(rs) - r_hat))
        # ... and the same draws at the failure point as it is now: how well the jammer itself is placed
        rs0 = self._radii(draws, sig_ab, np.full(N_SAMPLES, thr), floor_mw).max(axis=1)
        r_std0 = float(math.hypot(np.std(rs0), np.mean(rs0) - r_hat))
        r_tau = max(r_hat, 0.0)
        A = (q.p_tau ** (1.0 / r_tau)) if r_tau > 1e-6 else 1e-9
        return JammerEstimate(float(th[0]), float(th[1]), float(min(max(A, 1e-9), 1 - 1e-9)), r_tau,
                              np.asarray(cov), max(r_std, 1.0), max(min(r_std0, r_std), 1.0), float(rays.min()))


class CombinedEstimator:
    """The loss tracker and the interference estimate together (module doc of ``gcs.app.assembly``).

    With no RADIO_STATUS reading from any vehicle, or with vehicles reporting their own P
    (JAM_P: the tracker's model is then measured directly), it is the tracker. Otherwise a
    jammer both place (centres within their zones and ``match_m``) keeps the larger zone (the
    radio's where the tracker does not place it to ``max_pos_std_m``); one only the
    interference estimate finds is added; the list is ordered by zone uncertainty."""

    def __init__(self, tracker: Any, interference: InterferenceEstimator, match_m: float = 30.0,
                 blind_after_s: float = 5.0) -> None:
        self.tracker, self.interference, self.match_m = tracker, interference, match_m
        self.blind_after_s = blind_after_s
        self.last_interference: Estimate | None = None
        self._first_t: float | None = None
        self._jam_p = False

    def reset(self) -> None:
        self.tracker.reset()
        self.interference.reset()
        self._first_t, self._jam_p, self.last_interference = None, False, None

    def __getattr__(self, name: str) -> Any:  # the tracker's own views (n_measurements, ...)
        if name == "tracker":
            raise AttributeError(name)
        return getattr(self.tracker, name)

    def sensing(self, snap: Snapshot) -> str:
        if self._first_t is None:
            self._first_t = snap.t
        if snap.p_reported is not None and bool(np.any(snap.p_reported)):
            self._jam_p = True
        if self._jam_p:
            return "jam-p"
        if self.interference.seen:
            return "radio"
        return "loss-only" if snap.t - self._first_t >= self.blind_after_s else ""

    def update(self, snap: Snapshot) -> Estimate:
        est = self.tracker.update(snap)
        has_radio = snap.noise_dbm is not None and bool(np.any(np.isfinite(snap.noise_dbm)))
        if has_radio and not self.interference.seen:
            self.interference.seen = True
        how = self.sensing(snap)
        ie = None
        if how == "radio":  # not with JAM_P: its tick time (tens of ms) is the tracker's then
            ie = self.last_interference = self.interference.update(snap)
        cliff = self.interference.cliff_points(snap.t) if how == "radio" else None
        out = replace(est, jammers=list(est.jammers), sinr_margin_db=self.interference.sinr_margin_db, sensing=how,
                      sinr_margins_xy=self.interference.margins_xy if how == "radio" else None,
                      cliff_xy=cliff)
        if ie is None or how == "jam-p":  # a P the vehicles measure themselves: the tracker's, as before
            return out
        if not ie.informative:
            return out
        merged = list(out.jammers) if est.informative else []
        for j in ie.jammers:
            match = [k for k, t in enumerate(merged)
                     if math.dist((t.x, t.y), (j.x, j.y)) <= max(t.r_tau_m, j.r_tau_m) + self.match_m]
            if not match:
                merged.append(j)
                continue
            k = match[0]
            # the larger zone, of two that place the jammer: a loss fit that does not (paper worlds without
            # JAM_P: placed to +- 200-700 m with r_tau up to km) took the place of the radio's, every few ticks
            if j.r_tau_m > merged[k].r_tau_m or merged[k].pos_std_m > self.interference.q.max_pos_std_m:
                merged[k] = j
        merged.sort(key=lambda j: j.zone_std_m)
        return replace(out, jammers=merged, informative=True)
