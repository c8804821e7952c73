"""Refuse a demo mission that cannot succeed, before anything flies (issue 18).

The demo's runner holds the scenario's ground truth, so it can say up front what the GCS
would find out only after minutes of flight: a formation slot at the target inside a
jammer's danger radius (plus the GCS's margin) is a slot no vehicle can hold unjammed,
and a scenario flown there would end ``reached 0/N`` with nothing said. The GCS itself
never sees the jammers; this check is the runner's, not the controller's.

The swarm's size is checked too: the slot assignment is crossing-free (Hungarian) only up to
``HUNGARIAN_MAX_N`` vehicles; the planner itself has no other limit (it plans 250 vehicles
round a zone in well under a second), so a larger swarm is refused with that reason.
"""
from __future__ import annotations

import math

from gcs.control.slots import HUNGARIAN_MAX_N, facing
from models.world.field import make_field
from models.world.scenario import Scenario


def refusal(scenario: Scenario, margin_m: float = 0.0) -> str | None:
    """Why ``scenario`` cannot be flown, as one line, or None when it can."""
    sw = scenario.swarm
    if sw.vehicles > HUNGARIAN_MAX_N:
        return (f"refused: {sw.vehicles} vehicles, but the planner assigns formation slots without crossing paths "
                f"for at most {HUNGARIAN_MAX_N} (gcs.control.slots.HUNGARIAN_MAX_N)")
    target = (scenario.target.x, scenario.target.y)
    slots = facing([(sw.start.x, sw.start.y)], target, sw.vehicles, sw.formation, sw.spacing_m)
    # each jammer's disc enclosing its true P_tau zone: r_tau for a paper jammer (models.world.field)
    for j_i, (jx, jy, r_m) in enumerate(make_field(scenario).discs(), start=1):
        radius_m = r_m + margin_m
        for s_i, (x, y) in enumerate(slots, start=1):
            d_m = math.hypot(x - jx, y - jy)
            if d_m < radius_m:
                return (f"refused: formation slot {s_i} at the target ({x:.0f}, {y:.0f}) m is {d_m:.0f} m from "
                        f"jammer {j_i}, inside its danger radius {radius_m:.0f} m (r_tau + margin): no vehicle can hold it")
    return None
