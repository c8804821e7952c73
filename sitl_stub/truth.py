"""Ground truth of a stub run, for the demo report (the GCS never sees it).

``antijam sitl --truth-out FILE`` writes this JSON document atomically (a temporary
file in the same folder, then a rename) once a simulated second, but no more often
than every ``MIN_WALL_S`` wall seconds, and once more at exit::

    {
      "schema": "antijam/sitl-truth/1",
      "t_s": 42.0,                    # simulated seconds since the stub started
      "jammers": [                    # each jammer's law and zone (models.world.field zones()), local metres
        {"model": "paper", "x": 150.0, "y": 4.0, "A": 0.966, "k": 1.0, "r_tau_m": 20.04, "r50_m": 20.04},
        {"model": "sinr", "x": 60.0, "y": -30.0, "tx_dbm": -5.1, "shadow_sigma_db": 3.0, "shadow_corr_m": 30.0,
         "r50_nominal_m": 25.0,       # the asked-for nominal 50 % radius (no shadowing)
         "r_tau_m": 31.2, "r_tau_min_m": 19.8,   # the true P_tau zone's farthest and nearest edge from the jammer
         "r50_m": 31.2, "r50_min_m": 19.8}       # the same for the true 50 %-loss contour
      ],
      "discs": [[150.0, 4.0, 20.04], [60.0, -30.0, 31.2]],  # (x, y, r) enclosing each jammer's P_tau zone
      "p_tau": 0.5,
      "comm_range_m": 20.0,
      "vehicles": {
        "1": {                        # sysid, as a string
          "x": 12.3, "y": -4.0,       # local metres (east, north) around the scenario's home
          "alt_m": 30.0,              # above home
          "jammed": false,            # ever had P > P_tau (then stuck and silent for good)
          "jammed_at_s": null,        # simulated time it was jammed, or null
          "clearance_m": 88.0,        # distance to the true P_tau contour now (negative: inside)
          "min_clearance_m": 87.5,    # its smallest so far
          "contour_distance_m": 90.1, # distance to the true 50 %-loss contour now (negative: inside)
          "min_contour_distance_m": 89.0,   # its smallest so far
          "path_length_m": 16.2,      # horizontal distance flown
          "mission_done": false,      # flew its whole mission (last item reached)
          "p": 0.01,                  # true loss P now (the share of packets lost)
          "p_rate": 0.0,              # its dP/dt (1/s)
          "mode": "AUTO", "armed": true,
          "track": [[0.0, 0.0, 0.0], [1.0, 0.4, -0.1]]   # [t_s, x, y] once a simulated second (see below)
        }
      },
      "min_clearance_m": 87.5,        # the smallest over all vehicles
      "min_contour_distance_m": 89.0, # the same for the 50 %-loss contour
      "min_separation_m": 9.8,        # the closest two airborne vehicles came (3-D), null before two flew
      "separation": {"sysids": [2, 4], "t_s": 47.8},   # which two, and when
      "counters": {                   # dropped and refused input (Stub.counters(), vehicle.COUNTER_NAMES)
        "total": {"datagrams": 120, "invalid": 3, "bad_crc": 1, "unsigned": 2, ...},
        "vehicles": {"1": {"datagrams": 60, ...}}
      }
    }

Clearance and contour distance are the world's (``models.world.field``): for paper jammers
the distance to the nearest danger-disc edge (radius ``r_tau``, or ``r50`` for the 50 %
contour); for sinr jammers the distance to the true contour, traced round each jammer
(not a disc: shadowing and the GCS's own signal bend it). Null where there is no jammer.
The recorder here is pure; ``write_atomic`` is the only I/O.

Separation is measured at every world step between every two vehicles in the air (3-D, so
one climbing under another counts its height), for swarms up to ``SEPARATION_MAX_N``
(quadratic; a larger swarm gets null). The stub does not model collisions: a separation
near zero is two real vehicles touching.

The track is bounded: at most ``TRACK_MAX_POINTS`` points per vehicle (an hour at 1 Hz).
When the tracks would grow past that, every other point is dropped and the period
doubles (1 s, 2 s, 4 s, ...), so a long run at high ``--speed`` keeps its whole path,
more coarsely, in bounded memory (a run at ``--speed 1000`` grew to 11.7 GB before).
Points stay on multiples of the current period, ``track_period_s`` in the recorder.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from models.world.field import JammingField, PaperField
from models.world.jamming import Jammer
from sitl_stub.autopilot import MODE_NAMES

if TYPE_CHECKING:
    from sitl_stub.autopilot import Autopilot
    from sitl_stub.world import World

SCHEMA = "antijam/sitl-truth/1"
TRACK_PERIOD_S = 1.0
TRACK_MAX_POINTS = 3600
MIN_WALL_S = 0.5
SEPARATION_MAX_N = 200  # vehicles up to which separation is measured (pairs at every step)


class TruthRecorder:
    """Accumulates per-vehicle truth (path length, clearance, 1 Hz track) as the world steps."""

    def __init__(self, world: World, jammers: list[Jammer] | JammingField, p_tau: float, comm_range_m: float) -> None:
        self.field = PaperField(list(jammers), p_tau) if isinstance(jammers, list) else jammers
        self.p_tau = p_tau
        self.comm_range_m = comm_range_m
        self._prev = world.pos.copy()
        self.path_length_m = np.zeros(world.n)
        # discs round each jammer enclosing its P_tau zone and its 50 % contour: a vehicle
        # farther from every disc than its smallest distance so far cannot set a new one
        self._tau_discs = np.array(self.field.discs(), dtype=float).reshape(-1, 3)
        self._half_discs = np.array([(z["x"], z["y"], z["r50_m"]) for z in self.field.zones()], dtype=float).reshape(-1, 3)
        self.min_clearance_m = np.asarray(self.field.clearance(world.pos), dtype=float).reshape(world.n)
        self.min_contour_m = np.asarray(self.field.contour_distance(world.pos), dtype=float).reshape(world.n)
        self.tracks: list[list[list[float]]] = [[] for _ in range(world.n)]
        self.track_period_s = TRACK_PERIOD_S
        self._next_track_t = 0.0
        self.min_separation_m = math.inf
        self.separation: dict[str, Any] | None = None  # the closest pair's sysids and time
        self.observe(world, 0.0)

    def observe(self, world: World, now: float) -> None:
        """Account for the world as it is after a step ending at ``now`` (simulated s)."""
        self.path_length_m += np.linalg.norm(world.pos - self._prev, axis=1)
        self._prev = world.pos.copy()
        _lower(self.min_clearance_m, world.pos, self._tau_discs, self.field.clearance)
        if self.p_tau == 0.5:  # the same contour
            self.min_contour_m = self.min_clearance_m.copy()
        else:
            _lower(self.min_contour_m, world.pos, self._half_discs, self.field.contour_distance)
        self._separate(world, now)
        if now >= self._next_track_t:
            t = round(now, 3)
            for i, (x, y) in enumerate(world.pos.tolist()):
                self.tracks[i].append([t, round(x, 3), round(y, 3)])
            if self.tracks and len(self.tracks[0]) > TRACK_MAX_POINTS:
                self._thin_tracks()
            period = self.track_period_s
            self._next_track_t = math.floor(now / period + 1e-9) * period + period

    def _separate(self, world: World, now: float) -> None:
        """Lower ``min_separation_m`` to the closest two airborne vehicles now (module doc)."""
        up = np.flatnonzero(world.airborne())
        if len(up) < 2 or world.n > SEPARATION_MAX_N:
            return
        p = np.column_stack([world.pos[up], world.alt[up]])
        gaps = np.linalg.norm(p[:, None] - p[None], axis=-1)
        gaps[np.diag_indices(len(up))] = np.inf
        a, b = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
        if gaps[a, b] < self.min_separation_m:
            self.min_separation_m = float(gaps[a, b])
            self.separation = {"sysids": sorted([int(up[a]) + 1, int(up[b]) + 1]), "t_s": round(now, 3)}

    def _thin_tracks(self) -> None:
        """Keep every other track point (the first one included) and double the period."""
        self.tracks = [track[::2] for track in self.tracks]
        self.track_period_s *= 2.0

    def document(self, world: World, autopilots: list[Autopilot], now: float) -> dict[str, Any]:
        """The truth JSON document (see the module docstring)."""
        clearance_m, contour_m, p_rate = self.field.clearance(world.pos), self.field.contour_distance(world.pos), world.p_rate()
        vehicles = {}
        for i, ap in enumerate(autopilots):
            jat = float(world.jammed_at[i])
            vehicles[str(i + 1)] = {
                "x": round(float(world.pos[i, 0]), 3), "y": round(float(world.pos[i, 1]), 3),
                "alt_m": round(float(world.alt[i]), 3), "jammed": bool(world.jammed[i]),
                "jammed_at_s": None if math.isnan(jat) else round(jat, 3),
                "clearance_m": _num(clearance_m[i]), "min_clearance_m": _num(self.min_clearance_m[i]),
                "contour_distance_m": _num(contour_m[i]), "min_contour_distance_m": _num(self.min_contour_m[i]),
                "path_length_m": round(float(self.path_length_m[i]), 3),
                "mission_done": ap.mission_done, "p": float(world.p_true[i]), "p_rate": float(p_rate[i]),
                "mode": MODE_NAMES.get(ap.mode, str(ap.mode)), "armed": ap.armed, "track": list(self.tracks[i]),
            }
        return {
            "schema": SCHEMA, "t_s": round(now, 3),
            "jammers": self.field.zones(), "discs": [[round(float(v), 3) for v in d] for d in self.field.discs()],
            "p_tau": self.p_tau, "comm_range_m": self.comm_range_m, "vehicles": vehicles,
            "min_clearance_m": _num(self.min_clearance_m.min()) if world.n else None,
            "min_contour_distance_m": _num(self.min_contour_m.min()) if world.n else None,
            "min_separation_m": _num(self.min_separation_m), "separation": self.separation,
        }


def _lower(mins: np.ndarray, pos: np.ndarray, discs: np.ndarray, distance: Any) -> None:
    """``mins = min(mins, distance(pos))``, asking ``distance`` only for the vehicles a disc
    bound (distance to the disc's edge, never more than the true distance) does not rule out."""
    if not len(discs):
        return
    bound = np.min(np.hypot(pos[:, None, 0] - discs[None, :, 0], pos[:, None, 1] - discs[None, :, 1]) - discs[None, :, 2], axis=1)
    need = np.flatnonzero(bound < mins)
    if need.size:
        mins[need] = np.minimum(mins[need], distance(pos[need]))


def _num(x: float) -> float | None:
    """A JSON-safe number (no jammers: no clearance, null)."""
    x = float(x)
    return round(x, 3) if math.isfinite(x) else None


def write_atomic(path: str | Path, doc: dict[str, Any]) -> None:
    """Write ``doc`` as JSON to ``path`` so that readers never see a partial file."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(doc, f)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
