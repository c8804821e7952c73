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
nearest point (the planner keeps r_tau + 2 sd clear, plus a fixed margin).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.estimator.snapshot import Snapshot
from models.estimator.tracker import Tracker
from models.world.field import PaperField, SinrField
from models.world.formation import slots
from models.world.jamming import Jammer, strength_for_radius
from models.world.sinr import LinkBudget, SinrJammer, tx_for_r50

PACKETS, DT_S, SPEED_MPS, NEAR_M = 20, 0.5, 5.0, 60.0
Z90 = 1.6448536269514722
ESTIMATORS = (("tracker, paper model (zone off)", False), ("tracker + model-free zone (GCS default)", True))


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


def _flight(field: object, xy: tuple[float, float], r50: float, rng: np.random.Generator) -> list[Snapshot]:
    heading = rng.uniform(0.0, 2.0 * math.pi)
    along = np.array([math.cos(heading), math.sin(heading)])
    normal = np.array([-along[1], along[0]])
    off = slots(6, "triangle", spacing_m=float(rng.uniform(10.0, 15.0)))
    rot = np.array([[along[0], -along[1]], [along[1], along[0]]])
    off = off @ rot.T
    cross = r50 + float(np.abs(off).max()) + float(rng.uniform(2.0, 30.0))
    start = np.asarray(xy) - 150.0 * along + cross * normal * rng.choice([-1.0, 1.0])
    out = []
    for i, t in enumerate(np.arange(0.0, 200.0 / SPEED_MPS, DT_S)):
        pos = start + SPEED_MPS * t * along + off
        pm = rng.binomial(PACKETS, field.loss(pos)) / PACKETS  # type: ignore[attr-defined]
        out.append(Snapshot(pos, np.tile(SPEED_MPS * along, (6, 1)), pm, np.zeros(6), 20.0, 0.5, 1.0, PACKETS, float(t)))
    return out


def run(flights: int, seed: int, worlds: tuple[str, ...] = ("sinr", "paper"), progress=None) -> list[Row]:
    """The section's rows: each world x estimator over ``flights`` seeded flights."""
    rows = []
    for wi, kind in enumerate(worlds):
        rng = np.random.default_rng(seed + 1000 * wi)
        cases = [_world(kind, rng) for _ in range(flights)]
        snaps = [_flight(f, xy, r50, rng) for f, xy, r50, _ in cases]
        for name, zone in ESTIMATORS:
            if progress:
                progress(f"mismatched worlds: {kind}, {name}")
            r_err: list[float] = []
            p_err: list[float] = []
            inside: list[bool] = []
            small: list[bool] = []
            for (f, xy, r50, r50_min), fl in zip(cases, snaps):
                tr = Tracker(0.5, 1.0, 20.0, zone_model=zone)
                for s in fl:
                    e = tr.update(s)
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
            med = lambda a: float(np.median(a)) if a else float("nan")  # noqa: E731
            rows.append(Row(kind, name, len(small), flights, med(r_err), med(p_err),
                            float(np.mean(inside)) if inside else float("nan"), float(np.mean(small)) if small else float("nan")))
    return rows


def markdown(rows: list[Row]) -> str:
    lines = ["| world | estimator | ticks within 60 m | flights | r_tau err vs true 50% contour, median (m) | "
             "pos. err median (m) | true contour in stated 90% | false small zone |", "|" + "---|" * 8]
    for r in rows:
        lines.append(f"| {r.world} | {r.estimator} | {r.ticks} | {r.flights} | {r.r_err_median_m:.1f} | "
                     f"{r.pos_err_median_m:.1f} | {100 * r.in_90:.0f}% | {100 * r.false_small:.0f}% |")
    return "\n".join(lines)


def as_json(rows: list[Row]) -> list[dict]:
    out = []
    for r in rows:
        d = dict(r.__dict__)
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()})
    return out
