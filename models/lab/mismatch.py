"""The mismatched-world section of ``antijam eval`` (issue 19): estimators that assume the
paper's ``P = k A**r`` (or were trained on it) flown past jammers that follow radio physics
(``models.world.field.SinrField``: loss logistic in SINR), beside the model-free zone
estimate (``models.estimator.zone``), and the same on paper worlds for contrast.

Flights: six vehicles in a triangle 10-15 m apart fly straight at 5 m/s past one jammer
150-300 m from home, closest approach 2-30 m outside its nominal 50 % contour, measuring
what a real autopilot's link gives: the share of 20 packets lost per half-second window
(no JAM_P). Worlds: ``sinr`` with the 50 % contour 15-35 m out (``tx_for_r50``) and
shadowing of 0-4 dB (30 m correlation), or ``paper`` with r_tau 15-35 m. Scored on the
ticks with the swarm within 60 m of the jammer: the danger radius against the true 50 %
contour's mean radius (the traced zone), whether the truth is inside the stated 90 % interval
(r_tau +- 1.645 sd), and the false-small-zone rate: r_tau + 2 sd below the true contour's
nearest point (the planner keeps r_tau + 2 sd clear, plus a fixed margin). Two more columns
say whether the stated uncertainty covers the error: the position error within twice the
stated position std, and the whole true contour within r_tau + 2 zone std of the estimated
centre (what the planner's zone must hold).

The third estimator is the radio one (``models.estimator.interference``): the same flights
with each vehicle's RADIO_STATUS as the stub's SiK radios report it (``sitl_stub.link``, 1 dB
of noise, once a second), for a paper world its equivalent point jammer.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.estimator.interference import InterferenceEstimator
from models.estimator.snapshot import Snapshot
from models.estimator.tracker import Tracker
from models.world.field import PaperField, SinrField
from models.world.formation import slots
from models.world import sinr
from models.world.jamming import Jammer, strength_for_radius
from models.world.sinr import LinkBudget, SinrJammer, tx_for_r50

PACKETS, DT_S, SPEED_MPS, NEAR_M = 20, 0.5, 5.0, 60.0
Z90 = 1.6448536269514722
ESTIMATORS = (("tracker, paper model (zone off)", False), ("tracker + model-free zone (GCS default)", True),
              ("radio interference estimate (RADIO_STATUS)", None))
RADIO_S = 1.0  # a RADIO_STATUS reading (and an interference fit) a second


def _radio(field: object, link: LinkBudget, pos: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's (RSSI, noise) in dBm as its SiK radio reports them: the stub's levels
    (``models.world.sinr.interference_mw``, as ``sitl_stub.link.radio_levels``), 1 dB of noise,
    SiK's 1/1.9 dB steps (``(dBm + 127) 1.9`` within 0..254)."""
    i_mw = np.array([sinr.interference_mw(field, link, (float(x), float(y))) for x, y in pos])
    floor = 10.0 ** (link.noise_dbm / 10.0)
    s_mw = 10.0 ** (np.asarray(sinr.gcs_dbm(pos, link)) / 10.0)
    sik = lambda dbm: np.clip(np.round((dbm + rng.normal(0.0, 1.0, len(pos)) + 127.0) * 1.9), 0, 254) / 1.9 - 127.0  # noqa: E731
    return sik(10.0 * np.log10(s_mw + i_mw + floor)), sik(10.0 * np.log10(i_mw + floor))


@dataclass
class Row:
    world: str
    estimator: str
    ticks: int
    flights: int
    r_err_median_m: float
    pos_err_median_m: float
    in_90: float
    false_small: float
    pos_in_2sd: float = float("nan")
    zone_covered: float = float("nan")


def _world(kind: str, rng: np.random.Generator) -> tuple[object, tuple[float, float], float, float]:
    """(field, jammer xy, mean and smallest true 50 % radius)."""
    ang = rng.uniform(0.0, 2.0 * math.pi)
    dist = rng.uniform(150.0, 300.0)
    xy = (dist * math.cos(ang), dist * math.sin(ang))
    r = float(rng.uniform(15.0, 35.0))
    if kind == "paper":
        return PaperField([Jammer(xy[0], xy[1], float(strength_for_radius(r, 0.5)))], 0.5), xy, r, r
    link = LinkBudget()
    f = SinrField([SinrJammer(xy[0], xy[1], tx_for_r50(r, xy, link), shadow_sigma_db=float(rng.uniform(0.0, 4.0)))],
                  link, 0.5, seed=int(rng.integers(1 << 30)))
    radii = f.zone_radii(0.5)[0]
    return f, xy, float(radii.mean()), float(radii.min())


def _flight(field: object, xy: tuple[float, float], r50: float, rng: np.random.Generator,
            radio_rng: np.random.Generator) -> list[Snapshot]:
    """The swarm's snapshots: loss windows each tick, RADIO_STATUS once a second (``RADIO_S``; its
    noise from ``radio_rng``, so the loss draws are the same with or without it)."""
    heading = rng.uniform(0.0, 2.0 * math.pi)
    along = np.array([math.cos(heading), math.sin(heading)])
    normal = np.array([-along[1], along[0]])
    off = slots(6, "triangle", spacing_m=float(rng.uniform(10.0, 15.0)))
    rot = np.array([[along[0], -along[1]], [along[1], along[0]]])
    off = off @ rot.T
    cross = r50 + float(np.abs(off).max()) + float(rng.uniform(2.0, 30.0))
    start = np.asarray(xy) - 150.0 * along + cross * normal * rng.choice([-1.0, 1.0])
    out = []
    link = LinkBudget()
    rssi, noise, radio_t = np.full(6, np.nan), np.full(6, np.nan), np.full(6, np.nan)
    for i, t in enumerate(np.arange(0.0, 200.0 / SPEED_MPS, DT_S)):
        pos = start + SPEED_MPS * t * along + off
        pm = rng.binomial(PACKETS, field.loss(pos)) / PACKETS  # type: ignore[attr-defined]
        if i % round(RADIO_S / DT_S) == 0:
            rssi, noise = _radio(field, link, pos, radio_rng)
            radio_t = np.full(6, float(t))
        out.append(Snapshot(pos, np.tile(SPEED_MPS * along, (6, 1)), pm, np.zeros(6), 20.0, 0.5, 1.0, PACKETS, float(t),
                            rssi_dbm=rssi, noise_dbm=noise, radio_t=radio_t))
    return out


def run(flights: int, seed: int, worlds: tuple[str, ...] = ("sinr", "paper"), progress=None,
        radio: bool | None = None) -> list[Row]:
    """The section's rows: each world x estimator over ``flights`` seeded flights; the radio
    estimator's (a fit a second, ~0.1 s each) with ``radio``, by default when ``flights`` > 2 (the
    quick eval's two flights say nothing about its coverage)."""
    radio = flights > 2 if radio is None else radio
    rows = []
    for wi, kind in enumerate(worlds):
        rng = np.random.default_rng(seed + 1000 * wi)
        cases = [_world(kind, rng) for _ in range(flights)]
        snaps = [_flight(f, xy, r50, rng, np.random.default_rng([seed, wi, k])) for k, (f, xy, r50, _) in enumerate(cases)]
        edges = [_edge(f, xy) for f, xy, _, _ in cases]
        for name, zone in ESTIMATORS:
            if zone is None and not radio:
                continue
            if progress:
                progress(f"mismatched worlds: {kind}, {name}")
            r_err: list[float] = []
            p_err: list[float] = []
            inside: list[bool] = []
            small: list[bool] = []
            pos_ok: list[bool] = []
            covered: list[bool] = []
            for (f, xy, r50, r50_min), fl, edge in zip(cases, snaps, edges):
                tr: object = Tracker(0.5, 1.0, 20.0, zone_model=zone) if zone is not None else InterferenceEstimator()
                for i, s in enumerate(fl):
                    if zone is None and i % round(RADIO_S / DT_S):
                        continue  # the radio estimate is fitted when a reading comes in
                    e = tr.update(s)  # type: ignore[attr-defined]
                    if np.linalg.norm(s.positions.mean(axis=0) - np.asarray(xy)) >= NEAR_M:
                        continue
                    if not (e.informative and e.jammers):
                        small.append(True)  # nothing claimed near the jammer: no zone at all
                        continue
                    j = e.jammers[0]
                    r_err.append(abs(j.r_tau_m - r50))
                    p_err.append(math.hypot(j.x - xy[0], j.y - xy[1]))
                    inside.append(abs(j.r_tau_m - r50) <= Z90 * j.r_tau_std_m)
                    small.append(j.r_tau_m + 2.0 * j.r_tau_std_m < r50_min)
                    pos_ok.append(p_err[-1] <= 2.0 * j.pos_std_m)
                    covered.append(float(np.max(np.linalg.norm(edge - [j.x, j.y], axis=1))) <= j.r_tau_m + 2.0 * j.zone_std_m)
            med = lambda a: float(np.median(a)) if a else float("nan")  # noqa: E731
            share = lambda a: float(np.mean(a)) if a else float("nan")  # noqa: E731
            rows.append(Row(kind, name, len(small), flights, med(r_err), med(p_err), share(inside), share(small),
                            share(pos_ok), share(covered)))
    return rows


def _edge(field: object, xy: tuple[float, float]) -> np.ndarray:
    """The true 50 % contour as points (a paper world's: a circle of r_tau)."""
    if hasattr(field, "zone_radii"):
        radii = field.zone_radii(0.5)[0]
    else:
        radii = np.full(360, float(field.zones()[0]["r50_m"]))  # type: ignore[attr-defined]
    ang = np.deg2rad(np.arange(len(radii)) * 360.0 / len(radii))
    return np.asarray(xy) + radii[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)


def markdown(rows: list[Row]) -> str:
    lines = ["| world | estimator | ticks within 60 m | flights | r_tau err vs true 50% contour, median (m) | "
             "pos. err median (m) | true contour in stated 90% | false small zone | pos. err within 2 sd | "
             "true contour within r_tau + 2 zone sd |", "|" + "---|" * 10]
    pct = lambda v: f"{100 * v:.0f}%" if math.isfinite(v) else "-"  # noqa: E731
    for r in rows:
        lines.append(f"| {r.world} | {r.estimator} | {r.ticks} | {r.flights} | {r.r_err_median_m:.1f} | "
                     f"{r.pos_err_median_m:.1f} | {pct(r.in_90)} | {pct(r.false_small)} | {pct(r.pos_in_2sd)} | "
                     f"{pct(r.zone_covered)} |")
    return "\n".join(lines)


def as_json(rows: list[Row]) -> list[dict]:
    out = []
    for r in rows:
        d = dict(r.__dict__)
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()})
    return out
