"""A jammer that follows radio physics rather than the paper's ``P = k A**r``: loss vs SINR.

Pure numpy. Positions are metres in the local frame (x east, y north), arrays (..., 2).

The vehicle's link is the ground station's signal over the jammers' and the noise:

- received power, log-distance path loss (dBm): ``tx_dbm - ref_loss_db - 10 n log10(d / 1 m)``,
  ``d`` clamped to at least ``MIN_DISTANCE_M``; the GCS transmits from ``(gcs_x, gcs_y)``
  (home by default), each jammer from its own position, all with the same exponent ``n``
  (``LinkBudget.path_loss_exp``) and 1 m reference loss;
- each jammer's path also has log-normal shadowing: a zero-mean Gaussian field in dB over
  the vehicle's position with standard deviation ``shadow_sigma_db`` and exponential
  correlation ``exp(-d / shadow_corr_m)`` (Gudmundson's model). It is a seeded
  random-Fourier-feature field (``ShadowField``): ``N_FEATURES`` cosines whose
  frequencies are drawn from the exponential kernel's spectral density (the bivariate
  Cauchy distribution with scale ``1 / shadow_corr_m``; wavelengths under 10 m, multipath
  fading rather than shadowing, are left out), so any position can be evaluated without a grid
  and the same seed gives the same field;
- ``SINR_dB = S_dBm - 10 log10(sum_j 10**(J_j / 10) + 10**(noise_dbm / 10))``;
- packet loss is logistic in SINR: ``P = 1 / (1 + exp((SINR_dB - mid_db) / width_db))``:
  50 % at ``mid_db``, 1 % at ``mid_db + ln(99) width_db`` (about 4.6 widths higher).

The defaults (``LinkBudget()``) describe a 100 mW (20 dBm) telemetry radio at 915 MHz:
1 m free-space loss ``20 log10(4 pi / lambda)`` = 31.7 dB (32), exponent 2.5 (2: free
space, 3: cluttered ground links), noise floor -110 dBm (the thermal floor over ~250 kHz
plus a 10 dB noise figure), 50 % loss at 6 dB SINR, width 1.5 dB. With exponent 2.5 a
jammer whose 50 % contour is 25 m out has its 1 % contour about 22 m further: the issue's
"from 1 % to 50 % within about 20 m". Without jammers the link reaches ~4.8 km at 50 % (1.2 km with exponent 3).

``tx_for_r50`` gives the jammer power whose nominal (no shadowing) 50 % contour has radius
``r50_m``; the contour is not a circle (the GCS's own signal is weaker beyond the jammer),
so "radius" is where it crosses the circle round the GCS through the jammer: there the
GCS signal is what it is at the jammer, and the crossing is exactly ``r50_m`` from it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.world.jamming import danger_radius

MIN_DISTANCE_M = 1.0  # path loss is not extrapolated inside the 1 m reference distance
N_FEATURES = 256  # cosines per shadowing field: correlation error ~ 1/sqrt(N)
P_EPS = 1e-12  # the loss stays below 1 (as the paper model's)
# Variation over less than ~10 m is multipath fading, not shadowing (obstacles): wavelengths
# under 10 m are left out of the field (redrawn: ~5 % of the features at a 30 m correlation,
# so the variance stays sigma**2 and the correlation is exp(-d / L) beyond a few metres);
# dP/dt is then a smooth derivative and the zone's edge has no metre-scale fingers.
MIN_WAVELENGTH_M = 10.0
OMEGA_MAX = 2.0 * math.pi / MIN_WAVELENGTH_M  # rad/m
_CHUNK = 32_768  # positions evaluated at once by a shadowing field (memory: chunk x N_FEATURES)


@dataclass(frozen=True)
class LinkBudget:
    """The GCS link and the receiver: where the GCS transmits, powers, path loss, noise, loss curve."""

    gcs_x: float = 0.0  # m, the GCS antenna (home)
    gcs_y: float = 0.0
    tx_dbm: float = 20.0  # GCS transmit power (EIRP)
    path_loss_exp: float = 2.5  # log-distance exponent n
    ref_loss_db: float = 32.0  # path loss at 1 m
    noise_dbm: float = -110.0  # receiver noise floor
    mid_db: float = 6.0  # SINR of 50 % packet loss
    width_db: float = 1.5  # logistic width (dB per e-fold of the odds)

    def __post_init__(self) -> None:
        vals = (self.gcs_x, self.gcs_y, self.tx_dbm, self.path_loss_exp, self.ref_loss_db, self.noise_dbm,
                self.mid_db, self.width_db)
        if not all(math.isfinite(v) for v in vals):
            raise ValueError("link budget values must be finite")
        if not self.path_loss_exp > 0:
            raise ValueError(f"path_loss_exp must be > 0, got {self.path_loss_exp}")
        if not self.width_db > 0:
            raise ValueError(f"width_db must be > 0, got {self.width_db}")


@dataclass(frozen=True)
class SinrJammer:
    """One jammer: position (m), transmit power (dBm EIRP) and its shadowing (dB, m)."""

    x: float
    y: float
    tx_dbm: float
    shadow_sigma_db: float = 2.0
    shadow_corr_m: float = 30.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.tx_dbm, self.shadow_sigma_db, self.shadow_corr_m)):
            raise ValueError("jammer values must be finite")
        if self.shadow_sigma_db < 0:
            raise ValueError(f"shadow_sigma_db must be >= 0, got {self.shadow_sigma_db}")
        if not self.shadow_corr_m > 0:
            raise ValueError(f"shadow_corr_m must be > 0, got {self.shadow_corr_m}")


def received_dbm(tx_dbm: ArrayLike, distance_m: ArrayLike, link: LinkBudget) -> NDArray[np.float64]:
    """Log-distance received power (dBm) at ``distance_m`` from a transmitter of ``tx_dbm``."""
    d = np.maximum(np.asarray(distance_m, dtype=float), MIN_DISTANCE_M)
    return np.asarray(tx_dbm, dtype=float) - link.ref_loss_db - 10.0 * link.path_loss_exp * np.log10(d)


def loss_from_sinr(sinr_db: ArrayLike, link: LinkBudget) -> NDArray[np.float64]:
    """The logistic loss curve: ``1 / (1 + exp((SINR - mid) / width))``, below 1."""
    z = (np.asarray(sinr_db, dtype=float) - link.mid_db) / link.width_db
    p = 0.5 * (1.0 - np.tanh(0.5 * z))  # the logistic without overflow
    return np.clip(p, 0.0, 1.0 - P_EPS)


def sinr_for_loss(p: float, link: LinkBudget) -> float:
    """The SINR (dB) at which the loss is ``p`` (the logistic's inverse), 0 < p < 1."""
    if not 0.0 < p < 1.0:
        raise ValueError("need 0 < p < 1")
    return link.mid_db + link.width_db * math.log((1.0 - p) / p)


def gcs_dbm(positions: ArrayLike, link: LinkBudget) -> NDArray[np.float64]:
    """The GCS signal (dBm) received at ``positions`` (no shadowing)."""
    p = np.asarray(positions, dtype=float)
    d = np.hypot(p[..., 0] - link.gcs_x, p[..., 1] - link.gcs_y)
    return received_dbm(link.tx_dbm, d, link)


def link_range_m(p: float, link: LinkBudget) -> float:
    """Distance from the GCS beyond which noise alone gives loss above ``p`` (no jammer)."""
    margin = link.tx_dbm - link.ref_loss_db - link.noise_dbm - sinr_for_loss(p, link)
    return MIN_DISTANCE_M * 10.0 ** (margin / (10.0 * link.path_loss_exp)) if margin > 0 else 0.0


def _budget_mw(jammer_xy: tuple[float, float], link: LinkBudget) -> float:
    """The jammer power (mW) received at the jammer's own position at which the GCS link's SINR there is
    its 50 % point (``mid_db``): the GCS signal there over ``mid_db``, less the noise floor (<= 0: the
    link is lost there without any jammer)."""
    s = float(gcs_dbm(np.asarray(jammer_xy, dtype=float), link))
    return 10.0 ** ((s - link.mid_db) / 10.0) - 10.0 ** (link.noise_dbm / 10.0)


def tx_for_r50(r50_m: float, jammer_xy: tuple[float, float], link: LinkBudget) -> float:
    """Jammer power (dBm) whose nominal 50 % contour is ``r50_m`` out (module doc: where).

    Raises ValueError when the GCS link is already lost there without any jammer.
    """
    if not (math.isfinite(r50_m) and r50_m > 0):
        raise ValueError(f"r50_m must be > 0, got {r50_m}")
    budget_mw = _budget_mw(jammer_xy, link)
    if budget_mw <= 0.0:
        raise ValueError(f"the GCS link is lost at the jammer ({jammer_xy[0]:.0f}, {jammer_xy[1]:.0f}) "
                         "without it: no jammer power gives a 50 % contour there")
    r = max(r50_m, MIN_DISTANCE_M)
    return 10.0 * math.log10(budget_mw) + link.ref_loss_db + 10.0 * link.path_loss_exp * math.log10(r)


def r50_for_tx(tx_dbm: float, jammer_xy: tuple[float, float], link: LinkBudget) -> float:
    """The nominal 50 % radius (m) of a jammer of ``tx_dbm`` (``tx_for_r50``'s inverse; 0 when
    the link is lost there without it, ``MIN_DISTANCE_M`` for a jammer too weak to reach past it)."""
    budget_mw = _budget_mw(jammer_xy, link)
    if budget_mw <= 0.0:
        return 0.0
    excess = tx_dbm - link.ref_loss_db - 10.0 * math.log10(budget_mw)
    return max(10.0 ** (excess / (10.0 * link.path_loss_exp)), MIN_DISTANCE_M)


@dataclass(frozen=True)
class ShadowField:
    """Spatially correlated Gaussian shadowing in dB (random Fourier features, module doc)."""

    sigma_db: float
    corr_m: float
    seed: tuple[int, ...]
    n_features: int = N_FEATURES
    omega: NDArray[np.float64] = field(init=False, repr=False)  # (F, 2) rad/m
    phase: NDArray[np.float64] = field(init=False, repr=False)  # (F,)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(list(self.seed))
        omega = np.empty((0, 2))
        while len(omega) < self.n_features:
            z = rng.standard_normal((self.n_features, 2))
            g = np.abs(rng.standard_normal(self.n_features))
            # bivariate Cauchy (Student t, 1 dof) = the 2-D spectral density of exp(-d / L)
            w = z / np.maximum(g, 1e-12)[:, None] / self.corr_m
            omega = np.concatenate([omega, w[np.linalg.norm(w, axis=1) <= OMEGA_MAX]])
        object.__setattr__(self, "omega", omega[:self.n_features])
        object.__setattr__(self, "phase", rng.uniform(0.0, 2.0 * math.pi, self.n_features))

    def __call__(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Shadowing (dB) at ``positions`` (..., 2): shape (...)."""
        p = np.asarray(positions, dtype=float)
        shape = p.shape[:-1]
        if self.sigma_db == 0.0:
            return np.zeros(shape)
        flat = p.reshape(-1, 2)
        out = np.empty(len(flat))
        amp = self.sigma_db * math.sqrt(2.0 / self.n_features)
        for a in range(0, len(flat), _CHUNK):
            arg = flat[a:a + _CHUNK] @ self.omega.T + self.phase
            out[a:a + _CHUNK] = amp * np.cos(arg).sum(axis=1)
        return out.reshape(shape)


def shadow_fields(jammers: list[SinrJammer], seed: int) -> list[ShadowField]:
    """One independent shadowing field per jammer, from the world's ``seed`` and the jammer's index."""
    return [ShadowField(j.shadow_sigma_db, j.shadow_corr_m, (int(seed), 19, i)) for i, j in enumerate(jammers)]


def jammer_dbm(positions: ArrayLike, jammers: list[SinrJammer], link: LinkBudget,
               shadows: list[ShadowField]) -> NDArray[np.float64]:
    """Each jammer's received power (dBm, shadowing included) at ``positions``: shape (..., J)."""
    p = np.asarray(positions, dtype=float)
    if not jammers:
        return np.zeros(p.shape[:-1] + (0,))
    cols = []
    for j, sh in zip(jammers, shadows):
        d = np.hypot(p[..., 0] - j.x, p[..., 1] - j.y)
        cols.append(received_dbm(j.tx_dbm, d, link) + sh(p))
    return np.stack(cols, axis=-1)


def sinr_db(positions: ArrayLike, jammer_powers_dbm: NDArray[np.float64], link: LinkBudget) -> NDArray[np.float64]:
    """SINR (dB) at ``positions`` given the jammers' received powers (..., J) there."""
    s = gcs_dbm(positions, link)
    mw = np.sum(10.0 ** (jammer_powers_dbm / 10.0), axis=-1) + 10.0 ** (link.noise_dbm / 10.0)
    return s - 10.0 * np.log10(mw)


def sinr_loss(positions: ArrayLike, jammers: list[SinrJammer], link: LinkBudget,
              shadows: list[ShadowField]) -> NDArray[np.float64]:
    """True packet loss at ``positions`` (...): the logistic of the SINR."""
    return loss_from_sinr(sinr_db(positions, jammer_dbm(positions, jammers, link, shadows), link), link)


def interference_mw(law: object, link: LinkBudget, xy: tuple[float, float]) -> float:
    """The jammers' received power (mW) at ``xy``: a sinr world's, each jammer's power there
    with its shadowing; a paper world's (no radio physics), its equivalent point jammer at the
    jammer's position over the link's log-distance law, with the power that puts the link's
    50 % SINR (``mid_db``) on the paper's ``r_tau`` (``sitl_stub.link``'s module doc). What
    the stub's radios report (RADIO_STATUS) and the lab's flights feed the interference fit."""
    total = 0.0
    pos = np.asarray(xy, dtype=float)
    for f in getattr(law, "parts", [law]):
        if hasattr(f, "powers"):
            total += float(np.sum(10.0 ** (np.asarray(f.powers(pos)) / 10.0)))
            continue
        for j in getattr(f, "jammers", []):
            r_tau = float(danger_radius(j.A, f.p_tau, j.k))
            at_edge = _budget_mw((j.x, j.y), link)
            d = max(math.hypot(pos[0] - j.x, pos[1] - j.y), MIN_DISTANCE_M)
            total += max(at_edge, 0.0) * (max(r_tau, MIN_DISTANCE_M) / d) ** link.path_loss_exp
    return total
