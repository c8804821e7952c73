"""Small scene and flight generators for the estimator tests (the jamming model + the radios' noise)."""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models.world.formation import slots
from models.world.jamming import Jammer, disruption, disruption_rate, strength_for_radius
from models.world.measurement import measure_p
from models.estimator.snapshot import Snapshot


def scenes(n: int, distance_m: float, seed: int, r_tau_m: tuple[float, float] = (10.0, 40.0)) -> tuple[NDArray, NDArray, NDArray]:
    """n six-vehicle triangles (10-15 m) around the origin, each with a jammer ``distance_m`` from the
    centroid at a random bearing. Returns positions (n, 6, 2), jammers (n, 2), danger radii (n,)."""
    rng = np.random.default_rng(seed)
    pos = np.stack([slots(6, "triangle", rng.uniform(10, 15), rng.uniform(0, 2 * np.pi)) for _ in range(n)])
    ang = rng.uniform(0, 2 * np.pi, size=n)
    jam = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * distance_m
    return pos, jam, rng.uniform(*r_tau_m, size=n)


def true_p(pos: NDArray, jam: NDArray, r_tau: NDArray, p_tau: float = 0.5) -> NDArray:
    """True P (n, 6) of each scene."""
    return np.stack([disruption(pos[i], [Jammer(*jam[i], float(strength_for_radius(r_tau[i], p_tau)))]) for i in range(len(pos))])


def flight(
    jammers: list[Jammer], kind: str = "window", packets: int = 100, seed: int = 0, speed_mps: float = 5.0,
    dt_s: float = 0.5, length_m: float = 300.0, sigma: float = 0.1,
) -> list[Snapshot]:
    """A six-vehicle triangle flying east along y = 0 from x = 0, measured every ``dt_s``."""
    rng = np.random.default_rng(seed)
    off = slots(6, "triangle", 12.0, 0.0)
    vel = np.tile([speed_mps, 0.0], (6, 1))
    out = []
    for t in np.arange(0.0, length_m / speed_mps, dt_s):
        pos = off + [t * speed_mps, 0.0]
        pm = measure_p(disruption(pos, jammers), rng, kind, packets, sigma)
        out.append(Snapshot(pos, vel, pm, disruption_rate(pos, vel, jammers),
                            window_packets=packets if kind == "window" else None, t=float(t)))
    return out
