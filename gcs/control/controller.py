"""The control logic of the GCS as a sans-IO core: swarm state and time in, decisions out.

Each tick (``Controller.tick``): snapshot -> tracker -> danger zones (``gcs.control.zones``:
tracked over ticks, widened by distance and jitter, clipped by the P the vehicles
measure) -> which vehicles' remaining paths are threatened -> if any, re-plan every
vehicle still flying, jointly, from where it is, and hand back new missions for the
vehicles that need one. No sockets, no clock: ``now_s`` is vehicle time, so the same
code runs against the stub at any ``--speed`` and in tests.

Re-planning is rare by design (issue 4: "an estimate that moves a little does not
re-upload everything"): paths are planned ``plan_pad_m`` outside the zones, and a vehicle
gets a new mission only when its own path enters a zone (``urgent``: the service first
sends it one cheap reposition command to the new path's first waypoint, so it stops
approaching while the mission uploads), or when its path ends short of its slot because
the slot was inside a zone that has since shrunk. A mission being uploaded is never
replaced unless it is itself threatened. Zones that merely move or shrink change nothing.

Operator orders (``gcs.app.orders``, from the I/O thread while a tick may be running on
the worker): ``retarget`` queues a new formation target that the next tick applies
(new slots for every vehicle not lost, every one re-planned and sent urgently, reason
``"operator"`` or ``"abort"``); ``hold`` stops all new missions until ``resume`` (zones
are still tracked, and the first tick after it re-plans what the zones now threaten).

Safety (``gcs.control.safety.check_plan``, issue 6): a plan that fails the checks is never
sent. Its reasons go into ``Decision.alerts`` as ``"plan for sysid N not sent: ..."``
(the service publishes alerts on ``antijam/<swarm>/status``). A vehicle whose own
mission runs into a zone then gets the safe fallback if that passes: straight out of
the zone it is in, or a stop where it is.
"""
from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from gcs.control import planner, safety, slots
from gcs.control.geometry import segment_point_distance
from gcs.control.zones import ZoneKeeper, ZoneParams
from models.estimator.snapshot import Estimate, Snapshot

Array = NDArray[np.float64]
# A re-planned path that stays within this of the old one everywhere is not re-uploaded (m).
SAME_PATH_TOL_M = 2.0
# Wall seconds an upload in flight is left alone before a newer threat may replace it.
URGENT_WALL_S = 0.5
# A path ending this far from its slot was cut short by a zone over the slot (m).
GOAL_MOVED_M = 1.0
# Plan reasons that replace every vehicle's mission even when the path looks the same.
OPERATOR_REASONS = ("operator", "abort")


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
    # Paths keep this far outside the zones, so a zone may grow or move this much before
    # it threatens them (the re-planning hysteresis, m).
    plan_pad_m: float = 6.0
    # Arcs round a zone turn at most this much between waypoints (deg): fewer items.
    arc_step_deg: float = 40.0
    # A vehicle is re-planned at most this often (vehicle s), and the whole swarm's
    # non-urgent re-plans (goal freed) at most every ``min_replan_interval_s``.
    min_urgent_interval_s: float = 1.0
    min_replan_interval_s: float = 2.0
    p_tau: float = 0.5
    # Vehicles in the whole formation when this GCS flies one part of the swarm (gcs.edge.peers).
    swarm_size: int | None = None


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
    p: float = 0.0  # measured disruption
    busy: bool = False  # an upload to it is in flight
    guided_index: int | None = None  # repositioned to this waypoint of its newest path while it uploads


@dataclass
class MissionRequest:
    """Upload these waypoints (local metres, excluding the current position) to one vehicle."""

    sysid: int
    waypoints: list[tuple[float, float]]
    reason: str  # "initial" | "replan" | "operator" | "abort" | "safe-stop"
    version: int
    urgent: bool = False  # its mission runs into a zone: reposition it first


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
        zp = ZoneParams(margin_m=params.margin_m, sigma_k=params.sigma_margin, max_std_m=params.max_zone_std_m)
        self.keeper = ZoneKeeper(zp, params.p_tau)
        self.zones: list[Any] = []
        self.plan_zones: list[Any] = []
        self.goals: dict[int, tuple[float, float]] = {}
        self.paths: dict[int, Array] = {}  # sysid -> (M, 2) waypoints of its newest mission
        self.versions: dict[int, int] = {}
        self.replanned_at: dict[int, float] = {}
        self.arrived: set[int] = set()
        self.estimates: list[tuple[float, Estimate]] = []
        self.replans = 0
        self.last_replan_t = -math.inf
        self.reaction_m = 0.0
        self.clock_rate = 1.0
        self.last_estimate: Estimate | None = None
        self.held = False  # operator hold: no new missions (set from the I/O thread)
        # sysid -> plan reason: given a slot but no mission yet (not ready at a retarget, or its
        # request was dropped by the service during a hold); planned once ready, not busy, not held
        self.unsent: dict[int, str] = {}
        self._orders_lock = threading.Lock()
        self._retarget: tuple[tuple[float, float], str] | None = None

    # ---- operator orders (any thread; applied by the next tick) --------------------
    def retarget(self, target: tuple[float, float], reason: str = "operator") -> None:
        """Move the formation target (local m) and lift any hold: the next tick gives every
        vehicle not lost a slot there and a new mission with ``reason``."""
        with self._orders_lock:
            self._retarget = ((float(target[0]), float(target[1])), reason)
            self.held = False

    def hold(self) -> None:
        """Send no new missions until ``resume`` or ``retarget`` (zones are still tracked)."""
        self.held = True

    def resume(self) -> None:
        """Missions may go out again; the next tick re-plans what the zones threaten now."""
        self.held = False

    def mark_unsent(self, sysid: int, reason: str) -> None:
        """The mission planned for ``sysid`` was not sent (call between ticks): it gets a fresh
        plan to its slot once ready, not busy and not held, unless someone else (``gcs.fleet.takeover``)
        gives it a path first."""
        self.paths.pop(sysid, None)
        self.unsent[sysid] = reason

    @property
    def target(self) -> tuple[float, float]:
        """The formation target now, a queued retarget included (local m)."""
        with self._orders_lock:
            return self._retarget[0] if self._retarget is not None else self.params.target

    def _take_retarget(self) -> tuple[tuple[float, float], str] | None:
        with self._orders_lock:
            order, self._retarget = self._retarget, None
        if order is not None:
            self.params = replace(self.params, target=order[0])
        return order

    # ---- one tick -----------------------------------------------------------------
    def tick(self, now_s: float, snapshot: Snapshot | None, vehicles: list[VehicleView], start: bool,
             busy: bool = False, reaction_m: float = 0.0, clock_rate: float = 1.0,
             remote: Sequence[tuple[int, float, float]] = ()) -> Decision:
        """Decide at vehicle time ``now_s``. ``start``: the swarm is ready for its first plan;
        ``busy``: uploads are in flight (per vehicle: ``VehicleView.busy``); ``reaction_m``:
        how far a vehicle flies before a command can reach it (m), added to every zone so a
        threat is seen while there is time to act; ``clock_rate``: vehicle s per wall s;
        ``remote``: ``(sysid, x, y)`` of other parts' vehicles, for the formation (gcs.edge.peers)."""
        self.reaction_m = reaction_m
        self.clock_rate = max(clock_rate, 1e-3)
        d = Decision(t=now_s)
        est = None
        if snapshot is not None and snapshot.n > 0 and self.estimator is not None:
            est = d.estimate = self.estimator.update(snapshot)
            self.last_estimate = est
            self.estimates.append((now_s, est))
            self.keeper.window_packets = snapshot.window_packets
        live = [v for v in vehicles if not v.lost]
        pos = np.array([[v.x, v.y] for v in live], dtype=float).reshape(-1, 2)
        self.zones = self.keeper.update(est, pos, np.array([v.p for v in live], dtype=float), reaction_m)
        d.zones = list(self.zones)
        target_was = self.params.target
        order = self._take_retarget()
        if order is not None and self.goals:
            return self._apply_retarget(now_s, live, order[1], remote, d, target_was)
        self._note_arrivals(vehicles)
        flying = [v for v in live if v.sysid not in self.arrived]
        if self.held:
            return d
        if not self.goals:
            if start and vehicles and self._assign_goals(vehicles, remote):
                d.uploads = self._plan(flying, flying, set(), order[1] if order else "initial", d.alerts)
            elif start and vehicles:
                d.alerts.append(f"waiting for the rest of the swarm: {len({v.sysid for v in vehicles} | {s for s, _, _ in remote})}"
                                f" of {self.params.swarm_size} vehicles heard")
            return d
        if self.params.avoidance:  # with no zones left, a path cut short is still sent on to its slot
            d.uploads = self._replan(now_s, [v for v in flying if v.ready and v.sysid in self.paths], d)
        d.uploads += self._send_unsent(flying, d)
        return d

    def _send_unsent(self, flying: list[VehicleView], d: Decision) -> list[MissionRequest]:
        """Missions for the vehicles that were given a slot but no mission, once they can take one."""
        for s in [s for s in self.unsent if s in self.paths or s not in self.goals]:
            del self.unsent[s]  # given a path meanwhile (a fresh one after a restart), or no slot
        due = [v for v in flying if v.sysid in self.unsent and v.ready and not v.busy]
        out: list[MissionRequest] = []
        for reason in sorted({self.unsent[v.sysid] for v in due}):
            send = [v for v in due if self.unsent[v.sysid] == reason]
            ids = {v.sysid for v in send}
            joint = [v for v in flying if v.ready and (v.sysid in self.paths or v.sysid in ids)]
            out += self._plan(joint, send, set(), reason, d.alerts)
            for v in send:
                self.unsent.pop(v.sysid, None)
        return out

    def _apply_retarget(self, now_s: float, live: list[VehicleView], reason: str,
                        remote: Sequence[tuple[int, float, float]], d: Decision,
                        target_was: tuple[float, float]) -> Decision:
        """New slots at the new target for every vehicle not lost, and a mission for each one
        ready, sent urgently (reposition first: it turns at once, from AUTO or from a hold); the
        others (taking off, restarting) get theirs once ready. When no slots can be given (every
        vehicle lost, the rest of a larger swarm unheard) the old target and slots stay."""
        old = (dict(self.goals), set(self.arrived), target_was)
        self.goals.clear()
        if not live or not self._assign_goals(live, remote):
            d.alerts.append(f"{reason}: not applied, no vehicle to send to ({self.params.target[0]:.1f}, "
                            f"{self.params.target[1]:.1f}); the old slots stay")
            self.goals, self.arrived = old[0], old[1]
            self.params = replace(self.params, target=old[2])
            return d
        self.arrived.clear()
        ready = [v for v in live if v.ready]
        for v in live:
            if not v.ready:
                self.mark_unsent(v.sysid, reason)
        d.uploads = self._plan(ready, ready, {v.sysid for v in ready}, reason, d.alerts)
        d.replanned = True
        self.replans += 1
        self.last_replan_t = now_s
        for r in d.uploads:
            self.replanned_at[r.sysid] = now_s
        return d

    def _replan(self, now_s: float, flying: list[VehicleView], d: Decision) -> list[MissionRequest]:
        """New missions for the vehicles whose paths are threatened or whose slots came free."""
        if not flying:
            return []
        threat = self.threatened(flying)
        # a vehicle being uploaded to was sent towards a safe point already: its upload
        # gets some wall time to land before a newer zone may supersede it
        busy_gap = max(self.params.min_urgent_interval_s, URGENT_WALL_S * self.clock_rate)
        urgent = {v.sysid for v, t in zip(flying, threat)
                  if t and now_s - self.replanned_at.get(v.sysid, -math.inf)
                  >= (busy_gap if v.busy else self.params.min_urgent_interval_s)}
        freed: set[int] = set()
        if not urgent and now_s - self.last_replan_t >= self.params.min_replan_interval_s:
            freed = {v.sysid for v in flying if not v.busy and self._goal_freed(v)}
        if not urgent and not freed:
            return []
        out = self._plan(flying, [v for v in flying if v.sysid in urgent | freed], urgent, "replan", d.alerts)
        d.replanned = True
        self.replans += 1
        self.last_replan_t = now_s
        for r in out:
            self.replanned_at[r.sysid] = now_s
        return out

    # ---- zones and threats ----------------------------------------------------------
    def threat_zones(self) -> list[planner.Zone]:
        """The zones a path must stay out of now (the reaction distance included)."""
        return list(self.zones)

    def threatened(self, vehicles: list[VehicleView]) -> list[bool]:
        """Per vehicle: does its remaining path enter a threat zone? (vectorised over all legs)"""
        zones = self.threat_zones()
        if not zones or not vehicles:
            return [False] * len(vehicles)
        a, b, owner = [], [], []
        for i, v in enumerate(vehicles):
            rest = self.remaining(v)
            if rest is None or not len(rest):
                continue
            pts = np.vstack([[v.x, v.y], rest])
            a.append(pts[:-1])
            b.append(pts[1:])
            owner += [i] * (len(pts) - 1)
        if not owner:
            return [False] * len(vehicles)
        centres = np.array([[z.x, z.y] for z in zones])
        radii = np.array([z.radius_m for z in zones])
        a_, b_ = np.vstack(a), np.vstack(b)
        dist = segment_point_distance(a_, b_, centres)  # (legs, zones)
        bad = np.any((dist < radii[None, :]) & ~_leads_out(a_, b_, centres, radii, np.asarray(owner)), axis=1)
        out = [False] * len(vehicles)
        for i in np.asarray(owner)[bad]:
            out[int(i)] = True
        return out

    def _goal_freed(self, v: VehicleView) -> bool:
        """Its path stops short of its slot (a zone covered it) and the slot is clear now."""
        path, goal = self.paths.get(v.sysid), self.goals.get(v.sysid)
        if path is None or goal is None or math.dist(tuple(path[-1]), goal) <= GOAL_MOVED_M:
            return False
        return all(math.dist((z.x, z.y), goal) > z.radius_m + self.params.plan_pad_m for z in self.threat_zones())

    def remaining(self, v: VehicleView) -> Array | None:
        """The part of a vehicle's path still ahead of it (item 0 is home, waypoints from 1)."""
        path = self.paths.get(v.sysid)
        if path is None:
            return None
        if v.mission_version != self.versions.get(v.sysid):
            # not on board yet: all of it is ahead, or from the waypoint it was sent to
            return path[min(v.guided_index or 0, len(path) - 1):]
        first = max(v.mission_seq, 1) - 1
        return path[min(first, len(path) - 1):]

    # ---- planning -----------------------------------------------------------------
    def _assign_goals(self, vehicles: list[VehicleView], remote: Sequence[tuple[int, float, float]] = ()) -> bool:
        """Formation slots for every vehicle; False while the rest of a larger swarm is unheard."""
        size = self.params.swarm_size
        if size is not None and size > len(vehicles):  # one part of a larger swarm: gcs.control.slots
            goals = slots.part_goals([(v.sysid, v.x, v.y) for v in vehicles], remote, size, self.params.target,
                                     self.params.formation, self.params.spacing_m)
            self.goals.update(goals or {})
            return goals is not None
        pos = [(v.x, v.y) for v in vehicles]
        for v, slot in zip(vehicles, slots.formation_goals(pos, self.params.target, self.params.formation, self.params.spacing_m)):
            self.goals[v.sysid] = slot
        return True

    def _plan(self, flying: list[VehicleView], send: list[VehicleView], urgent: set[int], reason: str,
              alerts: list[str]) -> list[MissionRequest]:
        """Plan all of ``flying`` jointly (so paths do not cross); missions for ``send`` only."""
        flying = [v for v in flying if v.sysid in self.goals]
        if not flying:
            return []
        pos = np.array([[v.x, v.y] for v in flying], dtype=float)
        goals = np.array([self.goals[v.sysid] for v in flying], dtype=float)
        zones = self.threat_zones() if self.params.avoidance else []
        if zones:
            try:
                paths = planner.plan(pos, goals, zones, self.params.comm_range_m, clearance_m=self.params.plan_pad_m,
                                     arc_step_deg=self.params.arc_step_deg, move_unsafe_goals=True)
            except planner.PlanError as e:
                alerts.append(f"no plan: {e}")
                return []
        else:
            paths = [g.reshape(1, 2) for g in goals]
        self.plan_zones = zones
        wanted = {v.sysid for v in send}
        out = []
        for v, path in zip(flying, paths):
            if v.sysid not in wanted:
                continue
            req = self._request(v, np.asarray(path, dtype=float).reshape(-1, 2), reason, zones, alerts)
            if req is not None:
                req.urgent = v.sysid in urgent
                out.append(req)
        return out

    def _request(self, v: VehicleView, path: Array, reason: str, zones: list[Any], alerts: list[str]) -> MissionRequest | None:
        """The mission for ``path``, if it passes the safety checks and is new; else None
        (or the safe fallback, when the mission it has runs into a zone)."""
        here = np.array([v.x, v.y])
        problems = safety.check_plan(np.vstack([here, path]), zones, self.params.geofence)
        old = self.remaining(v)
        if problems:
            alerts.append(f"plan for sysid {v.sysid} not sent: {'; '.join(problems)}")
            if old is None or not planner.path_threatened(here, old, zones):
                return None  # it keeps the mission it has (safe), or none yet
            path, reason = self._fallback(v, zones, alerts)
            if path is None:
                return None
        elif reason not in OPERATOR_REASONS and reason != "initial" and old is not None and _same_path(old, path):
            return None
        self.paths[v.sysid] = path
        self.versions[v.sysid] = self.versions.get(v.sysid, 0) + 1
        return MissionRequest(v.sysid, [(float(x), float(y)) for x, y in path], reason, self.versions[v.sysid])

    def _fallback(self, v: VehicleView, zones: list[Any], alerts: list[str]) -> tuple[Array | None, str]:
        """Instead of a mission into a zone: straight out of the zone it is deepest in
        (``plan_pad_m`` past its edge), or a stop where it is; only if that passes the checks."""
        here = np.array([v.x, v.y])
        depth = [(z.radius_m - math.dist((v.x, v.y), (z.x, z.y)), z) for z in zones]
        inside = max((dz for dz in depth if dz[0] > 0), key=lambda dz: dz[0], default=None)
        if inside is None:
            path = here.reshape(1, 2)
        else:
            z = inside[1]
            away = here - np.array([z.x, z.y])
            n = float(np.linalg.norm(away))
            unit = away / n if n > 1e-6 else np.array([-1.0, 0.0])
            path = (np.array([z.x, z.y]) + unit * (z.radius_m + self.params.plan_pad_m)).reshape(1, 2)
        problems = safety.check_plan(np.vstack([here, path]), zones, self.params.geofence)
        if problems:
            alerts.append(f"plan for sysid {v.sysid} not sent: no safe fallback either: {'; '.join(problems)}")
            return None, "safe-stop"
        alerts.append(f"sysid {v.sysid}: flies the safe fallback to ({path[0, 0]:.1f}, {path[0, 1]:.1f}) instead")
        return path, "safe-stop"

    def _note_arrivals(self, vehicles: list[VehicleView]) -> None:
        for v in vehicles:
            g = self.goals.get(v.sysid)
            if g is not None and not v.lost and math.dist((v.x, v.y), g) <= self.params.arrive_radius_m:
                self.arrived.add(v.sysid)


def _leads_out(a: Array, b: Array, centres: Array, radii: Array, owner: NDArray[np.int64]) -> NDArray[np.bool_]:
    """(legs, zones): a vehicle's first leg that starts inside a zone and leads straight out
    of it (the planner's way out) is no threat from that zone."""
    first = np.r_[True, owner[1:] != owner[:-1]]
    da = np.linalg.norm(a[:, None, :] - centres[None], axis=-1)
    db = np.linalg.norm(b[:, None, :] - centres[None], axis=-1)
    outward = np.einsum("ld,lzd->lz", b - a, a[:, None, :] - centres[None]) >= 0.0
    return first[:, None] & (da < radii[None]) & (db >= radii[None]) & outward


def _same_path(a: Array, b: Array) -> bool:
    """Same number of waypoints, each within ``SAME_PATH_TOL_M``."""
    return a.shape == b.shape and bool(np.all(np.linalg.norm(a - b, axis=1) <= SAME_PATH_TOL_M))
