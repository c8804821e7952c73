"""Ground truth of a stub run, for the demo report (the GCS never sees it).

``antijam sitl --truth-out FILE`` writes this JSON document atomically (a temporary
file in the same folder, then a rename) once a simulated second, but no more often
than every ``MIN_WALL_S`` wall seconds, and once more at exit::

    {
      "schema": "antijam/sitl-truth/1",
      "t_s": 42.0,                    # simulated seconds since the stub started
      "jammers": [{"x": 150.0, "y": 4.0, "A": 0.966, "r_tau_m": 20.0}],   # local metres
      "p_tau": 0.5,
      "comm_range_m": 20.0,
      "vehicles": {
        "1": {                        # sysid, as a string
          "x": 12.3, "y": -4.0,       # local metres (east, north) around the scenario's home
          "alt_m": 30.0,              # above home
          "jammed": false,            # ever had P > P_tau (then stuck and silent for good)
          "jammed_at_s": null,        # simulated time it was jammed, or null
          "min_clearance_m": 87.5,    # smallest distance to a danger-disc edge so far (negative: inside)
          "path_length_m": 16.2,      # horizontal distance flown
          "mission_done": false,      # flew its whole mission (last item reached)
          "p": 0.01,                  # true disruption P now
          "mode": "AUTO", "armed": true,
          "track": [[0.0, 0.0, 0.0], [1.0, 0.4, -0.1]]   # [t_s, x, y] once a simulated second (see below)
        }
      },
      "min_clearance_m": 87.5,        # the smallest over all vehicles
      "counters": {                   # dropped and refused input (Stub.counters(), vehicle.COUNTER_NAMES)
        "total": {"datagrams": 120, "invalid": 3, "bad_crc": 1, "unsigned": 2, ...},
        "vehicles": {"1": {"datagrams": 60, ...}}
      }
    }

Clearance is ``models.world.jamming.clearance``: distance to the nearest single-jammer
danger-disc edge. The recorder here is pure; ``write_atomic`` is the only I/O.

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

from models.world.jamming import Jammer, clearance
from sitl_stub.autopilot import MODE_NAMES

if TYPE_CHECKING:
    from sitl_stub.autopilot import Autopilot
    from sitl_stub.world import World

SCHEMA = "antijam/sitl-truth/1"
TRACK_PERIOD_S = 1.0
TRACK_MAX_POINTS = 3600
MIN_WALL_S = 0.5


class TruthRecorder:
    """Accumulates per-vehicle truth (path length, clearance, 1 Hz track) as the world steps."""

    def __init__(self, world: World, jammers: list[Jammer], p_tau: float, comm_range_m: float) -> None:
        self.jammers = jammers
        self.p_tau = p_tau
        self.comm_range_m = comm_range_m
        self._prev = world.pos.copy()
        self.path_length_m = np.zeros(world.n)
        self.min_clearance_m = self._clearance(world)
        self.tracks: list[list[list[float]]] = [[] for _ in range(world.n)]
        self.track_period_s = TRACK_PERIOD_S
        self._next_track_t = 0.0
        self.observe(world, 0.0)

    def _clearance(self, world: World) -> np.ndarray:
        if not self.jammers:
            return np.full(world.n, math.inf)
        return np.asarray(clearance(world.pos, self.jammers, self.p_tau), dtype=float)

    def observe(self, world: World, now: float) -> None:
        """Account for the world as it is after a step ending at ``now`` (simulated s)."""
        self.path_length_m += np.linalg.norm(world.pos - self._prev, axis=1)
        self._prev = world.pos.copy()
        self.min_clearance_m = np.minimum(self.min_clearance_m, self._clearance(world))
        if now >= self._next_track_t:
            t = round(now, 3)
            for i, (x, y) in enumerate(world.pos.tolist()):
                self.tracks[i].append([t, round(x, 3), round(y, 3)])
            if self.tracks and len(self.tracks[0]) > TRACK_MAX_POINTS:
                self._thin_tracks()
            period = self.track_period_s
            self._next_track_t = math.floor(now / period + 1e-9) * period + period

    def _thin_tracks(self) -> None:
        """Keep every other track point (the first one included) and double the period."""
        self.tracks = [track[::2] for track in self.tracks]
        self.track_period_s *= 2.0

    def document(self, world: World, autopilots: list[Autopilot], now: float) -> dict[str, Any]:
        """The truth JSON document (see the module docstring)."""
        vehicles = {}
        for i, ap in enumerate(autopilots):
            jat = float(world.jammed_at[i])
            vehicles[str(i + 1)] = {
                "x": round(float(world.pos[i, 0]), 3), "y": round(float(world.pos[i, 1]), 3),
                "alt_m": round(float(world.alt[i]), 3), "jammed": bool(world.jammed[i]),
                "jammed_at_s": None if math.isnan(jat) else round(jat, 3),
                "min_clearance_m": _num(self.min_clearance_m[i]), "path_length_m": round(float(self.path_length_m[i]), 3),
                "mission_done": ap.mission_done, "p": float(world.p_true[i]),
                "mode": MODE_NAMES.get(ap.mode, str(ap.mode)), "armed": ap.armed, "track": list(self.tracks[i]),
            }
        return {
            "schema": SCHEMA, "t_s": round(now, 3),
            "jammers": [{"x": j.x, "y": j.y, "A": j.A, "r_tau_m": j.r_tau(self.p_tau)} for j in self.jammers],
            "p_tau": self.p_tau, "comm_range_m": self.comm_range_m, "vehicles": vehicles,
            "min_clearance_m": _num(self.min_clearance_m.min()) if world.n else None,
        }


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
