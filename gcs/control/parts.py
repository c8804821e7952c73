"""One formation over several GCS parts: which slot each part's vehicles fly to (pure numpy).

When one GCS flies a part of a larger swarm (config ``swarm_size``; the other parts'
vehicles are heard through ``gcs.edge.peers``), every part must give its vehicles their own
slots of the one formation, and no two parts may claim the same slot, without any
negotiation between them. ``part_goals`` is a rule every part applies alike.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from models.world import formation


def part_goals(own: Sequence[tuple[int, float, float]], remote: Sequence[tuple[int, float, float]],
               swarm_size: int, target: tuple[float, float], kind: str = "triangle",
               spacing_m: float = 10.0) -> dict[int, tuple[float, float]] | None:
    """Formation slots at ``target`` for this part's vehicles, ``{sysid: (x, y)}`` in metres.

    The rule every part applies alike, with nothing exchanged but telemetry: the
    formation is ``models.world.formation.slots`` for the whole swarm (``swarm_size``, or
    every vehicle known if more), heading from the centroid of every known vehicle
    (own and remote) to the target, and the vehicle with the r-th smallest sysid of all
    known takes slot r. Ranks are unique, so two parts never claim one slot; a swarm
    laid out at the start in sysid order (the stub, ArduPilot multi-instance SITL)
    thereby keeps its lateral order and no two straight paths cross. None while fewer
    than ``swarm_size`` vehicles are known (the other parts are not heard yet)."""
    everyone = {s: (x, y) for s, x, y in remote}
    everyone.update({s: (x, y) for s, x, y in own})
    if len(everyone) < swarm_size or not own:
        return None
    pts = np.array(list(everyone.values()), dtype=float)
    c = pts.mean(axis=0)
    heading = math.atan2(target[1] - c[1], target[0] - c[0])
    slots = np.asarray(target, dtype=float) + formation.slots(len(everyone), kind, spacing_m, heading)
    rank = {s: r for r, s in enumerate(sorted(everyone))}
    return {s: (float(slots[rank[s]][0]), float(slots[rank[s]][1])) for s, _, _ in own}
