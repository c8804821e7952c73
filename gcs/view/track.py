"""A run as the figures need it: each vehicle's positions over time, the GCS's estimates,
the paths it sent and the formation target.

Built from a ``.tlog`` afterwards (``read_tlog``: the vehicles' ``GLOBAL_POSITION_INT``;
the estimate frames and the ``target x y`` STATUSTEXTs the GCS wrote from sysid 255, see
``gcs.edge.tlog``; the ``MISSION_COUNT`` / ``MISSION_ITEM_INT`` it sent, as plans), or
filled in live. Times are vehicle (simulated) seconds; positions are local metres around
home. A frame without a vehicle time of its own (a mission item, a STATUSTEXT) is placed
by its record stamp, which the log keeps in vehicle time.
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from gcs.edge.tlog import GCS_SYSID
from models.world.geo import Home
from models.estimator.snapshot import Estimate, JammerEstimate


@dataclass
class Track:
    """Positions per sysid as sorted (t, x, y) lists, and estimates as sorted (t, Estimate)."""

    positions: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    estimates: list[tuple[float, Estimate]] = field(default_factory=list)
    plans: dict[int, list[tuple[float, list[tuple[float, float]]]]] = field(default_factory=dict)  # sysid -> (t, waypoints)
    targets: list[tuple[float, tuple[float, float]]] = field(default_factory=list)  # (t, formation target)

    def add_position(self, sysid: int, t: float, x: float, y: float) -> None:
        self.positions.setdefault(sysid, []).append((t, x, y))

    def add_estimate(self, t: float, estimate: Estimate) -> None:
        self.estimates.append((t, estimate))

    def sort(self) -> None:
        for samples in self.positions.values():
            samples.sort(key=lambda s: s[0])
        self.estimates.sort(key=lambda e: e[0])

    @property
    def span(self) -> tuple[float, float]:
        """(first, last) time of any position sample (s); (0, 0) when empty."""
        times = [s[0] for samples in self.positions.values() for s in (samples[0], samples[-1])]
        return (min(times), max(times)) if times else (0.0, 0.0)

    def positions_at(self, t: float) -> dict[int, tuple[float, float]]:
        """Each vehicle's last known position at time ``t`` (vehicles not yet heard are left out)."""
        out = {}
        for sysid, samples in sorted(self.positions.items()):
            i = bisect.bisect_right([s[0] for s in samples], t) - 1
            if i >= 0:
                out[sysid] = (samples[i][1], samples[i][2])
        return out

    def estimate_at(self, t: float) -> Estimate | None:
        """The latest estimate made at or before ``t``."""
        i = bisect.bisect_right([e[0] for e in self.estimates], t) - 1
        return self.estimates[i][1] if i >= 0 else None

    def plan_at(self, sysid: int, t: float) -> list[tuple[float, float]]:
        """The waypoints last sent to ``sysid`` at or before ``t`` (empty: none yet)."""
        plans = self.plans.get(sysid, [])
        i = bisect.bisect_right([p[0] for p in plans], t) - 1
        return plans[i][1] if i >= 0 else []

    def target_at(self, t: float) -> tuple[float, float] | None:
        """The formation target at ``t`` (None: the log never said)."""
        i = bisect.bisect_right([p[0] for p in self.targets], t) - 1
        return self.targets[i][1] if i >= 0 else (self.targets[0][1] if self.targets else None)

    def track_until(self, sysid: int, t: float) -> np.ndarray:
        """(k, 2) positions of ``sysid`` flown up to ``t``."""
        pts = [(x, y) for ts, x, y in self.positions.get(sysid, []) if ts <= t]
        return np.array(pts, dtype=float).reshape(-1, 2)

    def centroid_at(self, t: float) -> tuple[float, float] | None:
        pos = self.positions_at(t)
        if not pos:
            return None
        xy = np.array(list(pos.values()))
        return float(xy[:, 0].mean()), float(xy[:, 1].mean())


class _EstimateAssembler:
    """Collects the EST_N / EST_INF / EST<i> / EST<i>S frames of one estimate."""

    def __init__(self) -> None:
        self.t_ms: int | None = None
        self.count = 0
        self.informative = True
        self.parts: dict[int, dict[str, tuple[float, float, float]]] = {}

    def start(self, t_ms: int, count: int) -> None:
        self.t_ms, self.count, self.informative, self.parts = t_ms, count, True, {}

    def add_vect(self, name: str, x: float, y: float, z: float) -> Estimate | None:
        """Add one DEBUG_VECT; return the estimate once all its jammers are in."""
        if self.t_ms is None or not name.startswith("EST"):
            return None
        body, what = (name[3:-1], "S") if name.endswith("S") else (name[3:], "P")
        if not body.isdigit():
            return None
        self.parts.setdefault(int(body), {})[what] = (x, y, z)
        return self.finish() if self._complete() else None

    def _complete(self) -> bool:
        return all(len(self.parts.get(i, {})) == 2 for i in range(self.count))

    def finish(self) -> Estimate:
        jammers = []
        for i in range(self.count):
            (x, y, r), (pos_std, r_std, a) = self.parts[i]["P"], self.parts[i]["S"]
            jammers.append(JammerEstimate(x=x, y=y, A=a, r_tau_m=r, cov_xy=np.eye(2) * pos_std**2, r_tau_std_m=r_std))
        self.t_ms = None
        return Estimate(jammers=jammers, informative=self.informative)


def read_tlog(path: str | Path, home: Home | None = None) -> Track:
    """The track of a run from its ``.tlog``; ``home`` defaults to the first position heard."""
    conn = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    track = Track()
    est = _EstimateAssembler()
    gcs = _GcsFrames(track)
    try:
        while (msg := conn.recv_match(type=_READ)) is not None:
            src = msg.get_srcSystem()
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT" and src != GCS_SYSID:
                lat, lon = msg.lat / 1e7, msg.lon / 1e7
                if home is None:
                    home = Home(lat, lon)
                x, y = home.to_local(lat, lon)
                track.add_position(src, msg.time_boot_ms / 1000.0, x, y)
                gcs.offset_s = msg.time_boot_ms / 1000.0 - msg._timestamp
            elif kind in _GCS_SENT and home is not None:
                gcs.take(msg, home)
            elif src == GCS_SYSID and kind == "NAMED_VALUE_INT":
                _on_named_int(est, msg, track)
            elif src == GCS_SYSID and kind == "DEBUG_VECT":
                done = est.add_vect(msg.name, msg.x, msg.y, msg.z)
                if done is not None:
                    track.add_estimate(msg.time_usec / 1e6, done)
    finally:
        conn.close()
    track.sort()
    for plans in track.plans.values():
        plans.sort(key=lambda p: p[0])
    track.targets.sort(key=lambda p: p[0])
    return track


_GCS_SENT = ("MISSION_COUNT", "MISSION_ITEM_INT", "STATUSTEXT")
_READ = ["GLOBAL_POSITION_INT", "NAMED_VALUE_INT", "DEBUG_VECT", *_GCS_SENT]
NAV_WAYPOINT = 16  # MAV_CMD_NAV_WAYPOINT: the items that make a path


class _GcsFrames:
    """The plans (MISSION_COUNT then its items, as sent) and targets the GCS logged."""

    def __init__(self, track: Track) -> None:
        self.track = track
        self.offset_s: float | None = None  # vehicle time minus record stamp (s)
        self._items: dict[int, tuple[float, int, dict[int, tuple[float, float]]]] = {}

    def take(self, msg: object, home: Home) -> None:
        if self.offset_s is None:
            return
        t = msg._timestamp + self.offset_s  # type: ignore[attr-defined]
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "STATUSTEXT":
            self._text(msg, t)
        elif msg.get_srcSystem() != GCS_SYSID:  # type: ignore[attr-defined]
            return
        elif kind == "MISSION_COUNT":
            self._items[msg.target_system] = (t, int(msg.count), {})  # type: ignore[attr-defined]
        elif kind == "MISSION_ITEM_INT":
            self._item(msg, home)

    def _item(self, msg: object, home: Home) -> None:
        sysid = msg.target_system  # type: ignore[attr-defined]
        if sysid not in self._items:
            return
        t, count, items = self._items[sysid]
        if msg.command == NAV_WAYPOINT:  # type: ignore[attr-defined]
            items[msg.seq] = home.to_local(msg.x / 1e7, msg.y / 1e7)  # type: ignore[attr-defined]
        if msg.seq == count - 1:  # type: ignore[attr-defined]
            self.track.plans.setdefault(sysid, []).append((t, [items[k] for k in sorted(items)]))
            del self._items[sysid]

    def _text(self, msg: object, t: float) -> None:
        parts = str(msg.text).split()  # type: ignore[attr-defined]
        if msg.get_srcSystem() == GCS_SYSID and len(parts) == 3 and parts[0] == "target":  # type: ignore[attr-defined]
            try:
                self.track.targets.append((t, (float(parts[1]), float(parts[2]))))
            except ValueError:
                pass


def _on_named_int(est: _EstimateAssembler, msg: object, track: Track) -> None:
    name, value, t_ms = msg.name, int(msg.value), int(msg.time_boot_ms)  # type: ignore[attr-defined]
    if name == "EST_N":
        est.start(t_ms, value)
        if value == 0:
            track.add_estimate(t_ms / 1000.0, est.finish())
    elif name == "EST_INF" and est.t_ms == t_ms:
        est.informative = bool(value)
    elif name == "EST_INF" and track.estimates and abs(track.estimates[-1][0] * 1000 - t_ms) < 1:
        track.estimates[-1][1].informative = bool(value)  # EST_N = 0 finished it already
