"""The worlds ``antijam sweep`` flies its scenarios in (``--world``, ``--no-jam-p``, ``--cruise-mps``).

``--world paper`` (default): the paper's jammers, ``P = A**r``, danger radius ``r_tau``
uniform in 8-40 m (``gcs.cli.sweep``'s distribution, unchanged).

``--world sinr``: the same geometry (start, target, one or two jammers along the route,
offsets, keep-offs and gaps as ``gcs.cli.sweep`` documents, with the nominal 50 % radius in
the place of ``r_tau``), but every jammer follows the SINR law of ``models.world.sinr``,
its parameters drawn per scenario, uniformly:

- each jammer's nominal 50 %-loss contour radius ``r50_m``: 15-35 m (the issue's range;
  the true contour differs: shadowing bends it, and it reaches further on the side away
  from the GCS, whose signal is weaker there);
- its shadowing: standard deviation 0-3 dB, correlation distance 20-60 m (independent
  fields per jammer, seeded by the scenario);
- the link (``world.link``): path-loss exponent 2.0-3.0; the logistic width such that loss
  climbs from 1 % to 50 % over 15-25 m at the first jammer's nominal contour (width =
  ``10 n log10((r50 + span) / r50) / ln 99`` dB, 0.7-2.8 dB over these ranges); the GCS
  transmitter, 1 m loss, noise floor and 50 % SINR stay at ``LinkModel``'s defaults
  (20 dBm, 32 dB, -110 dBm, 6 dB: the link alone loses under 0.1 % inside 500 m);
- a draw is rejected (and drawn again) if the start or the target lies within 20 m of the
  disc enclosing a jammer's true ``P_tau`` zone (``models.world.field`` ``discs()``).

``--no-jam-p``: ``radio.report_jam_p = false``, the vehicles send no JAM_P/JAM_N (the GCS
sees the jamming only as lost packets). ``--cruise-mps X``: ``swarm.speed_mps = X``, the
vehicles' own default cruise (WPNAV_SPEED / MPC_XY_CRUISE; default: the scenario's 5 m/s).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from models.world.field import make_field
from models.world.scenario import ScenarioError, parse_scenario

WORLDS = ("paper", "sinr")
R_TAU_M = (8.0, 40.0)  # paper: danger radius
R50_M = (15.0, 35.0)  # sinr: nominal 50 % contour radius
PATH_LOSS_EXP = (2.0, 3.0)
SPAN_1_TO_50_M = (15.0, 25.0)
SHADOW_SIGMA_DB = (0.0, 3.0)
SHADOW_CORR_M = (20.0, 60.0)
CLEAR_OF_DISC_M = 20.0


def radius_range(world: str) -> tuple[float, float]:
    """The range the geometry draw takes each jammer's radius from."""
    return R50_M if world == "sinr" else R_TAU_M


def width_for_span(r50_m: float, span_m: float, path_loss_exp: float) -> float:
    """The logistic width (dB) for which loss climbs from 1 % to 50 % over ``span_m`` beyond ``r50_m``."""
    return 10.0 * path_loss_exp * math.log10((r50_m + span_m) / r50_m) / math.log(99.0)


def as_sinr(doc: dict[str, Any], rng: np.random.Generator) -> dict[str, Any] | None:
    """The drawn scenario ``doc`` (jammers with ``r_tau_m``) as a sinr world; None to draw again."""
    n = float(rng.uniform(*PATH_LOSS_EXP))
    jammers = []
    for j in doc["jammers"]:
        jammers.append({"model": "sinr", "x": j["x"], "y": j["y"], "r50_m": j["r_tau_m"],
                        "shadow_sigma_db": round(float(rng.uniform(*SHADOW_SIGMA_DB)), 2),
                        "shadow_corr_m": round(float(rng.uniform(*SHADOW_CORR_M)), 1)})
    width = width_for_span(jammers[0]["r50_m"], float(rng.uniform(*SPAN_1_TO_50_M)), n)
    out = {**doc, "jammers": jammers, "world": {"link": {"path_loss_exp": round(n, 3), "width_db": round(width, 3)}}}
    try:
        sc = parse_scenario(out, "<sweep sinr scenario>")
    except ScenarioError:
        return None
    ends = [(sc.swarm.start.x, sc.swarm.start.y), (sc.target.x, sc.target.y)]
    for x, y, r in make_field(sc).discs():
        if any(math.hypot(ex - x, ey - y) < r + CLEAR_OF_DISC_M for ex, ey in ends):
            return None
    return out


def with_radio_and_cruise(doc: dict[str, Any], jam_p: bool, cruise_mps: float | None) -> dict[str, Any]:
    """``doc`` with JAM_P on or off and the vehicles' cruise set (None: the scenario's default)."""
    out = dict(doc)
    if not jam_p:
        out["radio"] = {**out.get("radio", {}), "report_jam_p": False}
    if cruise_mps is not None:
        out["swarm"] = {**out.get("swarm", {}), "speed_mps": float(cruise_mps)}
    return out


def describe(world: str, jam_p: bool, cruise_mps: float | None) -> str:
    """One line naming the worlds flown (printed before the runs)."""
    if world == "sinr":
        law = (f"sinr worlds (r50 {R50_M[0]:g}-{R50_M[1]:g} m, path-loss exponent {PATH_LOSS_EXP[0]:g}-{PATH_LOSS_EXP[1]:g}, "
               f"1->50 % over {SPAN_1_TO_50_M[0]:g}-{SPAN_1_TO_50_M[1]:g} m, shadowing {SHADOW_SIGMA_DB[0]:g}-"
               f"{SHADOW_SIGMA_DB[1]:g} dB / {SHADOW_CORR_M[0]:g}-{SHADOW_CORR_M[1]:g} m)")
    else:
        law = f"paper worlds (r_tau {R_TAU_M[0]:g}-{R_TAU_M[1]:g} m)"
    cruise = "the scenario's cruise" if cruise_mps is None else f"vehicles cruising at {cruise_mps:g} m/s"
    return f"{law}, JAM_P {'on' if jam_p else 'off'}, {cruise}"


def zone_text(sc: Any) -> str:
    """Each jammer's zone for the per-run line: r_tau, or the sinr nominal r50 and the true contour's span."""
    parts = []
    for z in make_field(sc).zones():
        if z["model"] == "sinr":
            parts.append(f"sinr r50 {z['r50_nominal_m']:.0f} m, true 50 % contour {z['r50_min_m']:.0f}-{z['r50_m']:.0f} m")
        else:
            parts.append(f"r_tau {z['r_tau_m']:.0f} m")
    return ", ".join(parts)
