"""Jamming worlds: the true packet loss a vehicle suffers anywhere, whatever law it follows.

Pure numpy, no I/O. One interface (``JammingField``) for the stub, the data-set
generator, the truth file and the report's optimum; positions are local metres
(x east, y north), arrays (..., 2):

- ``loss(positions)``: the true loss probability P in [0, 1);
- ``rate(positions, velocities)``: dP/dt (1/s) of vehicles moving so;
- ``clearance(positions)``: signed distance (m) to the nearest true ``P_tau`` contour,
  negative inside (a vehicle is jammed where ``loss > p_tau``);
- ``discs()``: one ``(x, y, r)`` per jammer, centred on it, enclosing its ``P_tau`` zone;
- ``contour_distance(positions)``: signed distance (m) to the true 50 %-loss contour
  (the truth file's ``contour_distance_m``);
- ``zones()``: a JSON-ready description of each jammer's law and zone (the truth file).

Worlds:

- ``PaperField``: the paper's ``P = k A**r`` (``models.world.jamming``), numbers unchanged;
  its zones are discs of radius ``r_tau``;
- ``SinrField``: loss logistic in SINR (``models.world.sinr``). Its zones are not discs:
  each jammer's zone is the set where the combined loss is at least the level and this
  jammer's received power is the strongest, traced as a star polygon round the jammer
  (``models.world.contour``, every degree; a point over the level the polygon
  misses between two rays counts as on the edge, distance 0). The union of the jammers' zones is the
  region ``loss >= level``, except beyond the GCS link's own range (noise alone over the
  level, ``sinr.link_range_m``), which is the radio's limit, not a jammer's zone. The disc
  round a jammer enclosing its polygon is conservative: it holds the whole zone and more;
- ``CombinedField``: several worlds at once (paper and sinr jammers in one scenario),
  combined as independent losses; clearance and contours are the nearest of the parts'.
  Contours are computed lazily on first use and kept (the field never changes).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from models.world import contour, sinr
from models.world.jamming import Jammer, danger_radius, disruption, disruption_rate
from models.world.sinr import LinkBudget, SinrJammer

if TYPE_CHECKING:
    from models.world.scenario import Scenario

Disc = tuple[float, float, float]
RATE_STEP_M = 0.5  # the sinr world's dP/dt: a central difference over this much path
SHADOW_REACH_SIGMAS = 4.0  # a zone is scanned out to where +4 sigma of shadowing could reach
MAX_REACH_M = 20_000.0


class JammingField(Protocol):
    """What every jamming world answers (module doc)."""

    p_tau: float

    def loss(self, positions: ArrayLike) -> NDArray[np.float64]: ...
    def rate(self, positions: ArrayLike, velocities: ArrayLike) -> NDArray[np.float64]: ...
    def clearance(self, positions: ArrayLike) -> NDArray[np.float64]: ...
    def discs(self) -> list[Disc]: ...
    def contour_distance(self, positions: ArrayLike) -> NDArray[np.float64]: ...
    def zones(self) -> list[dict[str, Any]]: ...


def _shape(positions: ArrayLike) -> tuple[int, ...]:
    return np.asarray(positions, dtype=float).shape[:-1]


@dataclass(frozen=True)
class PaperField:
    """The paper's world: ``P = 1 - prod_j (1 - k A_j**r_j)``."""

    jammers: list[Jammer]
    p_tau: float

    def loss(self, positions: ArrayLike) -> NDArray[np.float64]:
        return disruption(positions, self.jammers)

    def rate(self, positions: ArrayLike, velocities: ArrayLike) -> NDArray[np.float64]:
        return disruption_rate(positions, velocities, self.jammers)

    def _edge(self, positions: ArrayLike, level: float) -> NDArray[np.float64]:
        if not self.jammers:
            return np.full(_shape(positions), math.inf)
        p = np.asarray(positions, dtype=float)[..., None, :]
        centres = np.array([[j.x, j.y] for j in self.jammers])
        radii = np.array([self._radius(j, level) for j in self.jammers])
        return np.min(np.linalg.norm(p - centres, axis=-1) - radii, axis=-1)

    @staticmethod
    def _radius(j: Jammer, level: float) -> float:
        return float(danger_radius(j.A, level, j.k))

    def clearance(self, positions: ArrayLike) -> NDArray[np.float64]:
        return self._edge(positions, self.p_tau)

    def contour_distance(self, positions: ArrayLike) -> NDArray[np.float64]:
        return self._edge(positions, 0.5)

    def discs(self) -> list[Disc]:
        return [(j.x, j.y, self._radius(j, self.p_tau)) for j in self.jammers]

    def zones(self) -> list[dict[str, Any]]:
        return [{"model": "paper", "x": j.x, "y": j.y, "A": j.A, "k": j.k, "r_tau_m": self._radius(j, self.p_tau),
                 "r50_m": self._radius(j, 0.5)} for j in self.jammers]


@dataclass
class SinrField:
    """Loss logistic in SINR, log-distance path loss, correlated shadowing (``models.world.sinr``)."""

    jammers: list[SinrJammer]
    link: LinkBudget
    p_tau: float
    seed: int = 0
    shadows: list[sinr.ShadowField] = field(init=False, repr=False)
    _radii: dict[float, list[NDArray[np.float64]]] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        if not 0.0 < self.p_tau < 1.0:
            raise ValueError("need 0 < p_tau < 1")
        self.shadows = sinr.shadow_fields(self.jammers, self.seed)

    def powers(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Each jammer's received power (dBm) at ``positions``: (..., J)."""
        return sinr.jammer_dbm(positions, self.jammers, self.link, self.shadows)

    def loss(self, positions: ArrayLike) -> NDArray[np.float64]:
        return sinr.loss_from_sinr(sinr.sinr_db(positions, self.powers(positions), self.link), self.link)

    def rate(self, positions: ArrayLike, velocities: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(positions, dtype=float)
        v = np.broadcast_to(np.asarray(velocities, dtype=float), p.shape)
        speed = np.linalg.norm(v, axis=-1)
        u = v / np.maximum(speed, 1e-12)[..., None]
        h = 0.5 * RATE_STEP_M
        return (self.loss(p + h * u) - self.loss(p - h * u)) / RATE_STEP_M * speed

    # --- zones -----------------------------------------------------------------------
    def zone_radii(self, level: float) -> list[NDArray[np.float64]]:
        """Per jammer, the outermost radius of its zone at ``level`` along each ray (``contour.ANGLES``)."""
        if level not in self._radii:
            self._radii[level] = [self._trace(k, level) for k in range(len(self.jammers))]
        return self._radii[level]

    def _trace(self, k: int, level: float) -> NDArray[np.float64]:
        j, link = self.jammers[k], self.link
        reach = sinr.link_range_m(level, link)

        def inside(pts: NDArray[np.float64]) -> NDArray[np.bool_]:
            pw = self.powers(pts)
            strongest = pw[..., k] >= pw.max(axis=-1)
            near_gcs = np.hypot(pts[..., 0] - link.gcs_x, pts[..., 1] - link.gcs_y) < reach
            return (sinr.loss_from_sinr(sinr.sinr_db(pts, pw, link), link) >= level) & strongest & near_gcs

        s = float(sinr.gcs_dbm(np.array([j.x, j.y]), link))
        excess = j.tx_dbm - link.ref_loss_db - s + sinr.sinr_for_loss(level, link) + SHADOW_REACH_SIGMAS * j.shadow_sigma_db
        r_max = min(1.5 * 10.0 ** (excess / (10.0 * link.path_loss_exp)) + 5.0, MAX_REACH_M)
        while True:
            radii, saturated = contour.star_radii(inside, (j.x, j.y), r_max)
            if not saturated or r_max >= MAX_REACH_M:
                return radii
            r_max = min(2.0 * r_max, MAX_REACH_M)

    def _distance(self, positions: ArrayLike, level: float) -> NDArray[np.float64]:
        out = np.full(_shape(positions), math.inf)
        for j, radii in zip(self.jammers, self.zone_radii(level)):
            out = np.minimum(out, contour.signed_distance(positions, (j.x, j.y), radii))
        # a point over the level that the polygon misses (between two rays) is on the edge
        return np.where((out > 0) & (self.loss(positions) >= level), 0.0, out)

    def clearance(self, positions: ArrayLike) -> NDArray[np.float64]:
        return self._distance(positions, self.p_tau)

    def contour_distance(self, positions: ArrayLike) -> NDArray[np.float64]:
        return self._distance(positions, 0.5)

    def discs(self) -> list[Disc]:
        return [(j.x, j.y, float(r.max(initial=0.0))) for j, r in zip(self.jammers, self.zone_radii(self.p_tau))]

    def zones(self) -> list[dict[str, Any]]:
        out = []
        for j, r_tau, r50 in zip(self.jammers, self.zone_radii(self.p_tau), self.zone_radii(0.5)):
            out.append({"model": "sinr", "x": j.x, "y": j.y, "tx_dbm": round(j.tx_dbm, 3),
                        "shadow_sigma_db": j.shadow_sigma_db, "shadow_corr_m": j.shadow_corr_m,
                        "r50_nominal_m": round(sinr.r50_for_tx(j.tx_dbm, (j.x, j.y), self.link), 3),
                        "r_tau_m": round(float(r_tau.max(initial=0.0)), 3),  # the enclosing disc
                        "r_tau_min_m": round(float(r_tau.min()), 3),
                        "r50_m": round(float(r50.max(initial=0.0)), 3), "r50_min_m": round(float(r50.min()), 3)})
        return out


@dataclass(frozen=True)
class CombinedField:
    """Several worlds at once, their losses independent: ``P = 1 - prod_f (1 - P_f)``."""

    parts: list[Any]
    p_tau: float

    def loss(self, positions: ArrayLike) -> NDArray[np.float64]:
        survive = np.ones(_shape(positions))
        for f in self.parts:
            survive = survive * (1.0 - f.loss(positions))
        return np.clip(1.0 - survive, 0.0, 1.0 - sinr.P_EPS)

    def rate(self, positions: ArrayLike, velocities: ArrayLike) -> NDArray[np.float64]:
        losses = [f.loss(positions) for f in self.parts]
        out = np.zeros(_shape(positions))
        for i, f in enumerate(self.parts):
            others = np.prod([1.0 - q for k, q in enumerate(losses) if k != i], axis=0) if len(losses) > 1 else 1.0
            out = out + f.rate(positions, velocities) * others
        return out

    def _nearest(self, positions: ArrayLike, what: str) -> NDArray[np.float64]:
        out = np.full(_shape(positions), math.inf)
        for f in self.parts:
            out = np.minimum(out, getattr(f, what)(positions))
        return out

    def clearance(self, positions: ArrayLike) -> NDArray[np.float64]:
        return self._nearest(positions, "clearance")

    def contour_distance(self, positions: ArrayLike) -> NDArray[np.float64]:
        return self._nearest(positions, "contour_distance")

    def discs(self) -> list[Disc]:
        return [d for f in self.parts for d in f.discs()]

    def zones(self) -> list[dict[str, Any]]:
        return [z for f in self.parts for z in f.zones()]


def make_field(scenario: Scenario) -> JammingField:
    """The scenario's jamming world: paper jammers, sinr jammers, or both combined."""
    p_tau = scenario.world.p_tau
    paper = scenario.jammer_list()
    sinr_jammers = scenario.sinr_jammers() if hasattr(scenario, "sinr_jammers") else []
    if not sinr_jammers:
        return PaperField(paper, p_tau)
    field_ = SinrField(sinr_jammers, scenario.link_budget(), p_tau, scenario.seed)
    return field_ if not paper else CombinedField([PaperField(paper, p_tau), field_], p_tau)
