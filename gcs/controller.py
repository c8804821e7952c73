"""The control logic of the GCS as a sans-IO core: swarm state and time in, decisions out.

Each tick (``Controller.tick``): snapshot -> tracker -> danger zones (informative
estimates only; a zone once seen is kept and refined, jammers do not vanish) -> if any
vehicle's remaining path is threatened (``planner.needs_replan``) -> re-plan every
vehicle still flying, jointly, from where it is -> safety check -> the missions that
changed are handed back to be uploaded. No sockets, no clock: ``now_s`` is vehicle
time, so the same code runs against the stub at any ``--speed`` and in tests.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs import planner, safety
from models import formation
from models.snapshot import Estimate, Snapshot

# A re-planned path that stays within this of the old one everywhere is not re-uploaded (m).
SAME_PATH_TOL_M = 2.0
# While uploads are in flight an urgent re-plan waits at least this much wall time (s).
URGENT_WALL_S = 0.5


class Estimator(Protocol):
    def update(self, snapshot: Snapshot) -> Estimate: ...


@dataclass(frozen=True)
class ControlParams:
    """What the control logic needs from the config, as plain values (metres, seconds)."""

    target: tuple[float, float]
    formation: str = "triangle"
    spacing_m: float = 10.0
    comm_range_m: float = 20.0
    avoidance: bool = True
    margin_m: float = 4.0
    sigma_margin: float = 2.0
    # Estimates less certain than this are not turned into zones (m, position std).
    max_zone_std_m: float = 60.0
    geofence: Any = None
    arrive_radius_m: float = 3.0
    # Re-plan for a zone that merely changed at most this often (vehicle s), and only
    # when no upload is in flight; a path that enters a zone re-plans at most every
    # ``min_urgent_interval_s`` (an upload must get the chance to finish).
    min_replan_interval_s: float = 2.0
    min_urgent_interval_s: float = 1.0


@dataclass
class VehicleView:
    """One vehicle as the controller sees it."""

    sysid: int
    x: float
    y: float
    ready: bool  # airborne and able to take a mission
    mission_seq: int = -1  # the vehicle's current mission item (item 0 = home)
    lost: bool = False
    mission_version: int = 0  # which of our missions it is flying (0: none yet)


@dataclass
class MissionRequest:
    """Upload these waypoints (local metres, excluding the current position) to one vehicle."""

    sysid: int
    waypoints: list[tuple[float, float]]
    reason: str  # "initial" | "replan"
    version: int


@dataclass
class Decision:
    """What one tick decided."""

    t: float
    estimate: Estimate | None = None
    zones: list[Any] = field(default_factory=list)
    uploads: list[MissionRequest] = field(default_factory=list)
    alerts: list[str] = field(default_factory=list)
    replanned: bool = False


class Controller:
    """Plans the swarm's missions; remembers what each vehicle was told."""

    def __init__(self, params: ControlParams, estimator: Estimator | None) -> None:
        self.params = params
        self.estimator = estimator
        self.zones: list[Any] = []
        self.plan_zones: list[Any] = []
        self.goals: dict[int, tuple[float, float]] = {}
        self.paths: dict[int, NDArray[np.float64]] = {}  # sysid -> (M, 2) waypoints of its mission
        self.versions: dict[int, int] = {}
        self.arrived: set[int] = set()
        self.estimates: list[tuple[float, Estimate]] = []
        self.replans = 0
        self.last_replan_t = -math.inf
        self.reaction_m = 0.0
        self.clock_rate = 1.0
        self.last_estimate: Estimate | None = None

    # ---- one tick -----------------------------------------------------------------
    def tick(self, now_s: float, snapshot: Snapshot | None, vehicles: list[VehicleView], start: bool,
             busy: bool = False, reaction_m: float = 0.0, clock_rate: float = 1.0) -> Decision:
        """Decide at vehicle time ``now_s``. ``start``: the swarm is ready for its first plan;
        ``busy``: uploads are in flight (only an urgent re-plan interrupts them);
        ``reaction_m``: how far a vehicle flies before a new mission can reach it (m), added
        to every zone so that a threat is seen while there is still time to act on it;
        ``clock_rate``: vehicle seconds per wall second (uploads take wall time)."""
        self.reaction_m = reaction_m
        self.clock_rate = max(clock_rate, 1e-3)
        d = Decision(t=now_s)
        if snapshot is not None and snapshot.n > 0 and self.estimator is not None:
            d.estimate = self.estimator.update(snapshot)
            self.last_estimate = d.estimate
            self.estimates.append((now_s, d.estimate))
            self._refresh_zones(d.estimate)
        d.zones = list(self.zones)
        self._note_arrivals(vehicles)
        flying = [v for v in vehicles if not v.lost and v.sysid not in self.arrived]
        if not self.goals:
            if start and vehicles:
                self._assign_goals(vehicles)
                d.uploads = self._plan(flying, "initial", d.alerts)
            return d
        if self.params.avoidance and self._should_replan(now_s, flying, busy):
            d.uploads = self._plan([v for v in flying if v.ready and v.sysid in self.paths], "replan", d.alerts)
            d.replanned = True
            self.replans += 1
            self.last_replan_t = now_s
        return d

    def _should_replan(self, now_s: float, flying: list[VehicleView], busy: bool) -> bool:
        """A path entering a zone re-plans soon; a zone that merely changed waits for a quiet moment."""
        since = now_s - self.last_replan_t
        urgent_gap = self.params.min_urgent_interval_s
        if busy:  # let the uploads in flight land: they take wall time, whatever the clock
            urgent_gap = max(urgent_gap, URGENT_WALL_S * self.clock_rate)
        if since < urgent_gap:
            return False
        if any(planner.path_threatened(np.array([v.x, v.y]), r, self.zones)
               for v in flying if (r := self.remaining(v)) is not None and len(r)):
            return True
        return not busy and since >= self.params.min_replan_interval_s and self._threatened(flying)

    # ---- zones --------------------------------------------------------------------
    def _refresh_zones(self, est: Estimate) -> None:
        if not est.informative:
            return
        good = [j for j in est.jammers if j.pos_std_m <= self.params.max_zone_std_m]
        if good:
            self.zones = [
                planner.zone_from_estimate(j, margin_m=self.params.margin_m + self.reaction_m,
                                           sigma_margin=self.params.sigma_margin)
                for j in good
            ]

    def _threatened(self, flying: list[VehicleView]) -> bool:
        if not self.zones:
            return False
        for v in flying:
            rest = self.remaining(v)
            if rest is not None and len(rest) and planner.needs_replan(np.array([v.x, v.y]), rest, self.plan_zones, self.zones):
                return True
        return False

    def remaining(self, v: VehicleView) -> NDArray[np.float64] | None:
        """The part of a vehicle's path still ahead of it (item 0 is home, waypoints from 1)."""
        path = self.paths.get(v.sysid)
        if path is None:
            return None
        if v.mission_version != self.versions.get(v.sysid):
            return path  # the new mission is not on board yet: all of it is ahead
        first = max(v.mission_seq, 1) - 1
        return path[min(first, len(path) - 1):]

    # ---- planning -----------------------------------------------------------------
    def _assign_goals(self, vehicles: list[VehicleView]) -> None:
        pos = np.array([[v.x, v.y] for v in vehicles], dtype=float)
        tx, ty = self.params.target
        c = pos.mean(axis=0)
        heading = math.atan2(ty - c[1], tx - c[0])
        offsets = formation.slots(len(vehicles), self.params.formation, self.params.spacing_m, heading)
        slots = np.array([tx, ty]) + offsets
        perm = planner.assign_slots(pos, np.array([tx, ty]), slots)
        for i, v in enumerate(vehicles):
            self.goals[v.sysid] = (float(slots[perm[i]][0]), float(slots[perm[i]][1]))

    def _plan(self, flying: list[VehicleView], reason: str, alerts: list[str]) -> list[MissionRequest]:
        flying = [v for v in flying if v.sysid in self.goals]
        if not flying:
            return []
        pos = np.array([[v.x, v.y] for v in flying], dtype=float)
        goals = np.array([self.goals[v.sysid] for v in flying], dtype=float)
        zones = list(self.zones) if self.params.avoidance else []
        if zones:
            goals = np.array([planner.nearest_safe_point(g, zones) for g in goals])
            try:
                paths = planner.plan(pos, goals, zones, self.params.comm_range_m)
            except planner.PlanError as e:
                alerts.append(f"no plan: {e}")
                return []
        else:
            paths = [g.reshape(1, 2) for g in goals]
        self.plan_zones = zones
        out = []
        for v, path in zip(flying, paths):
            req = self._request(v, np.asarray(path, dtype=float).reshape(-1, 2), reason, zones, alerts)
            if req is not None:
                out.append(req)
        return out

    def _request(self, v: VehicleView, path: NDArray[np.float64], reason: str, zones: list[Any], alerts: list[str]) -> MissionRequest | None:
        problems = safety.check_plan(np.vstack([[v.x, v.y], path]), zones, self.params.geofence)
        old = self.remaining(v)
        if problems:
            alerts.extend(f"sysid {v.sysid}: {p}" for p in problems)
            here = np.array([v.x, v.y])
            if old is not None and not planner.path_threatened(here, old, zones):
                return None  # keep flying a mission that is safe rather than a flawed new one
            # the mission it has runs into a zone: a plan that leads away is the better of two
        if reason != "initial" and old is not None and _same_path(old, path):
            return None
        self.paths[v.sysid] = path
        self.versions[v.sysid] = self.versions.get(v.sysid, 0) + 1
        return MissionRequest(v.sysid, [(float(x), float(y)) for x, y in path], reason, self.versions[v.sysid])

    def _note_arrivals(self, vehicles: list[VehicleView]) -> None:
        for v in vehicles:
            path = self.paths.get(v.sysid)
            g = tuple(path[-1]) if path is not None and len(path) else self.goals.get(v.sysid)
            if g is not None and not v.lost and math.dist((v.x, v.y), g) <= self.params.arrive_radius_m:
                self.arrived.add(v.sysid)


def _same_path(a: NDArray[np.float64], b: NDArray[np.float64]) -> bool:
    """Same number of waypoints, each within ``SAME_PATH_TOL_M``."""
    return a.shape == b.shape and bool(np.all(np.linalg.norm(a - b, axis=1) <= SAME_PATH_TOL_M))
