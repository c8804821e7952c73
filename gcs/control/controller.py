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

Operator orders (``gcs.app.orders``) are handed over by the service between ticks, never
while one runs, so the controller needs no lock: ``retarget`` queues a new formation
target that the next tick applies (new slots for every vehicle not lost, every one
re-planned and sent urgently, reason ``"operator"`` or ``"abort"``). The hold is not the
controller's: it reads the mode keeper's flag (``held``, ``gcs.fleet.modes``) and sends
no new missions while it is up (zones are still tracked, and the first tick after it
re-plans what the zones now threaten).

A restarted GCS's takeover (``gcs.fleet.takeover``) tells the controller what it found
through ``adopt``, ``forget``, ``give_slots`` and ``new_path``, between ticks.

Safety (``gcs.control.safety.check_plan``, issue 6): a plan that fails the checks is never
sent. Its reasons go into ``Decision.alerts`` as ``"plan for sysid N not sent: ..."``
(the service publishes alerts on ``antijam/<swarm>/status``). A vehicle whose own
mission runs into a zone then gets the safe fallback if that passes: straight out of
the zone it is in, or a stop where it is.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.control import planner, retarget, safety, slots, tighten
from gcs.control.caution import Caution, CautionParams
from gcs.control.decision import ControlParams, Decision, Estimator, MissionRequest, VehicleView
from gcs.control.threats import safe_fallback, same_path, threatened
from gcs.control.zones import ZoneKeeper, ZoneParams
from models.estimator.snapshot import Estimate, Snapshot

__all__ = ["ControlParams", "Controller", "Decision", "Estimator", "MissionRequest", "VehicleView"]

Array = NDArray[np.float64]
# Wall seconds an upload in flight is left alone before a newer threat may replace it.
URGENT_WALL_S = 0.5
# A path ending this far from its slot was cut short by a zone over the slot (m).
GOAL_MOVED_M = 1.0
# The longest gap between ticks counted into the reaction distance (vehicle s).
MAX_GAP_S = 10.0
# Plan reasons that replace every vehicle's mission even when the path looks the same.
OPERATOR_REASONS = ("operator", "abort")


class Controller:
    """Plans the swarm's missions; remembers what each vehicle was told."""

    def __init__(self, params: ControlParams, estimator: Estimator | None,
                 held: Callable[[], bool] | None = None) -> None:
        self.params = params
        self._held = held or (lambda: False)  # the mode keeper's hold flag (gcs.fleet.modes)
        self.estimator = estimator
        zp = ZoneParams(margin_m=params.margin_m, sigma_k=params.sigma_margin, max_std_m=params.max_zone_std_m,
                        far_sigma_share=params.far_sigma_share, clip_pad_m=params.plan_pad_m)
        self.keeper = ZoneKeeper(zp, params.p_tau)
        self.zones: list[Any] = []
        self.plan_zones: list[Any] = []
        self.goals: dict[int, tuple[float, float]] = {}
        self.paths: dict[int, Array] = {}  # sysid -> (M, 2) waypoints of its newest mission
        self.versions: dict[int, int] = {}
        self.replanned_at: dict[int, float] = {}
        self.arrived: set[int] = set()
        self.estimates: deque[tuple[float, Estimate]] = deque(maxlen=64)  # the newest only (issue 13: nothing read the rest)
        self.replans = 0
        self.last_replan_t = -math.inf
        self.last_tighten_t = -math.inf
        self.last_tick_t = -math.inf
        self.near = False  # some vehicle measures a P near the threshold: no horizon
        self.reaction_m = 0.0
        self.clock_rate = 1.0
        self.last_estimate: Estimate | None = None
        # sysid -> plan reason: given a slot but no mission yet (not ready at a retarget, or its
        # request was dropped by the service during a hold); planned once ready, not busy, not held
        self.unsent: dict[int, str] = {}
        self._retarget: tuple[tuple[float, float], str] | None = None
        self.caution = Caution(CautionParams(blind_mps=params.blind_speed_mps))  # slows the swarm while loss rises unexplained (gcs.control.caution)

    @property
    def held(self) -> bool:
        """Operator hold: no new missions (the mode keeper's flag)."""
        return self._held()

    # ---- operator orders (between ticks; applied by the next tick) -----------------
    def retarget(self, target: tuple[float, float], reason: str = "operator") -> None:
        """Move the formation target (local m): the next tick gives every vehicle not lost a
        slot there and a new mission with ``reason``. Call between ticks."""
        self._retarget = ((float(target[0]), float(target[1])), reason)

    def mark_unsent(self, sysid: int, reason: str) -> None:
        """The mission planned for ``sysid`` was not sent (call between ticks): it gets a fresh
        plan to its slot once ready, not busy and not held, unless someone else (``gcs.fleet.takeover``)
        gives it a path first."""
        self.paths.pop(sysid, None)
        self.unsent[sysid] = reason

    @property
    def target(self) -> tuple[float, float]:
        """The formation target now, a queued retarget included (local m)."""
        return self._retarget[0] if self._retarget is not None else self.params.target

    # ---- what a restarted GCS found (gcs.fleet.takeover; between ticks) ------------
    def adopt(self, missions: dict[int, tuple[tuple[float, float], Array]],
              target: tuple[float, float] | None = None) -> dict[int, int]:
        """Fly on missions read back (sysid -> (slot, path), m) as this controller's own,
        the formation ``target`` moved to where they fly when given; their versions."""
        if target is not None:
            self.params = replace(self.params, target=target)
        out = {}
        for sysid, (goal, path) in missions.items():
            self.goals[sysid] = goal
            out[sysid] = self.new_path(sysid, path)
        return out

    def forget(self, sysids: set[int]) -> set[int]:
        """Forget what restarted vehicles were flying (arrival, path, re-plan times); returns
        those with a slot, which need a fresh path once airborne again."""
        for s in sysids:
            self.arrived.discard(s)
            self.paths.pop(s, None)
            self.replanned_at.pop(s, None)
        return {s for s in sysids if s in self.goals}

    def give_slots(self, goals: dict[int, tuple[float, float]]) -> None:
        """Slots (m) for vehicles that had none (found late, or their download failed)."""
        self.goals.update(goals)

    def new_path(self, sysid: int, path: Array) -> int:
        """``path`` (M, 2) is what ``sysid`` is sent now (a fresh path after a restart, or one
        read back); its mission version."""
        self.paths[sysid] = np.array(path, dtype=float).reshape(-1, 2)
        self.versions[sysid] = self.versions.get(sysid, 0) + 1
        return self.versions[sysid]

    def _take_retarget(self) -> tuple[tuple[float, float], str] | None:
        order, self._retarget = self._retarget, None
        if order is not None:
            self.params = replace(self.params, target=order[0])
        return order

    # ---- one tick -----------------------------------------------------------------
    def tick(self, now_s: float, snapshot: Snapshot | None, vehicles: list[VehicleView], start: bool,
             busy: bool = False, reaction_m: float = 0.0, clock_rate: float = 1.0,
             remote: Sequence[tuple[int, float, float]] = (), speed_mps: float = 5.0, cycle_s: float = 1.0) -> Decision:
        """Decide at vehicle time ``now_s``. ``start``: the swarm is ready for its first plan;
        ``busy``: uploads are in flight (per vehicle: ``VehicleView.busy``); ``reaction_m``:
        how far a vehicle flies from a decision until a command has turned it (m); the tick adds
        how far the fastest vehicle flew since the last tick (the control period, or more when
        a tick came late), and every zone grows by the sum so a threat is seen while there is
        time to act; ``clock_rate``: vehicle s per wall s;
        ``remote``: ``(sysid, x, y)`` of other parts' vehicles, for the formation (gcs.edge.peers);
        ``speed_mps``: the planned cruise and ``cycle_s`` one control-and-upload cycle (vehicle s),
        from which the caution speed is made (``gcs.control.caution``)."""
        # a tick that comes late (a loaded machine) is flown through too: the reaction
        # distance includes how far the fastest vehicle flew since the last tick
        gap_s = min(max(now_s - self.last_tick_t, 0.0), MAX_GAP_S) if math.isfinite(self.last_tick_t) else 0.0
        self.last_tick_t = now_s
        fastest = float(np.max(np.linalg.norm(snapshot.velocities, axis=1))) if snapshot is not None and snapshot.n else 0.0
        self.reaction_m = reaction_m + fastest * gap_s
        self.clock_rate = max(clock_rate, 1e-3)
        d = Decision(t=now_s)
        est = None
        if snapshot is not None and snapshot.n > 0 and self.estimator is not None:
            est = d.estimate = self.estimator.update(snapshot)
            self.last_estimate = est
            self.estimates.append((now_s, est))
            self.keeper.window_packets = snapshot.window_packets
        live = [v for v in vehicles if not v.lost]
        # the horizon holds only while every vehicle measures a small P: once one is near
        # a jammer, every zone is acted on at once, however wide (a late or lost estimate
        # must not let the swarm fly on into it)
        self.near = any(v.p >= self.params.far_p_share * self.params.p_tau for v in live)
        pos = np.array([[v.x, v.y] for v in live], dtype=float).reshape(-1, 2)
        # every zone grows by the reaction distance, so that a threat is seen while there is
        # time to act (with a threat horizon too: a zone placed late, from close by, needs it),
        # less the part of it the plan pad is taken to keep (``reaction_covered_m``, 0 by default)
        covered = self.params.plan_pad_m if self.params.reaction_covered_m is None else self.params.reaction_covered_m
        self.zones = self.keeper.update(est, pos, np.array([v.p for v in live], dtype=float), max(self.reaction_m - covered, 0.0))
        d.zones = list(self.zones)
        target_was = self.params.target
        order = self._take_retarget()
        if order is not None and self.goals:
            return retarget.apply_retarget(self, now_s, live, order[1], remote, d, target_was)
        self._note_arrivals(vehicles)
        flying = [v for v in live if v.sysid not in self.arrived]
        if self.goals and self.params.avoidance:
            d.speed = self.caution.update(now_s, flying, est if est is not None else self.last_estimate, speed_mps, cycle_s,
                                          self.zones)
            if d.speed is not None:
                d.alerts.append(d.speed.reason)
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
        d.uploads += retarget.send_unsent(self, flying, d)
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
            return self._tighten(now_s, flying, d)
        out = self._plan(flying, [v for v in flying if v.sysid in urgent | freed], urgent, "replan", d.alerts)
        d.notes.append(f"re-plan: {'threatened ' + str(sorted(urgent)) if urgent else ''}{' freed ' + str(sorted(freed)) if freed else ''}"
                       f" by zones {_zones_text(self.zones)}; {len(out)} mission(s)")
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
        """Per vehicle: does its remaining path enter a threat zone? (``gcs.control.threats``)"""
        far = self.params.threat_horizon_m > 0 and not self.near
        horizon = self.params.threat_horizon_m + self.reaction_m if far else math.inf
        return threatened([(v.x, v.y) for v in vehicles], [self.remaining(v) for v in vehicles], self.threat_zones(), horizon,
                          self.reaction_m + self.params.plan_pad_m)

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
        joint = self.joint_paths(flying, alerts)
        if joint is None:
            return []
        paths, zones = joint
        self.plan_zones = zones
        wanted = {v.sysid for v in send}
        out = []
        for v, path in zip(flying, paths):
            if v.sysid not in wanted:
                continue
            req = self.request(v, np.asarray(path, dtype=float).reshape(-1, 2), reason, zones, alerts)
            if req is not None:
                req.urgent = v.sysid in urgent
                out.append(req)
        return out

    def joint_paths(self, flying: list[VehicleView], alerts: list[str]) -> tuple[list[Array], list[Any]] | None:
        """One path per vehicle of ``flying`` (each has a slot), planned jointly from where
        each is, and the zones they keep out of; None when there is nobody or no plan."""
        if not flying:
            return None
        pos = np.array([[v.x, v.y] for v in flying], dtype=float)
        goals = np.array([self.goals[v.sysid] for v in flying], dtype=float)
        zones = self.threat_zones() if self.params.avoidance else []
        if not zones:
            return [g.reshape(1, 2) for g in goals], zones
        ahead = [None if (r := self.remaining(v)) is None else np.vstack([[v.x, v.y], r]) for v in flying]
        try:
            return planner.plan(pos, goals, zones, self.params.comm_range_m, clearance_m=self.params.plan_pad_m,
                                lane_m=self.params.lane_m, arc_step_deg=self.params.arc_step_deg,
                                move_unsafe_goals=True, ahead=ahead if self.params.keep_sides else None), zones
        except planner.PlanError as e:
            alerts.append(f"no plan: {e}")
            return None

    def _tighten(self, now_s: float, flying: list[VehicleView], d: Decision) -> list[MissionRequest]:
        """Shorter safe paths for vehicles whose zones have shrunk, every ``tighten_interval_s``
        (``gcs.control.tighten.shorter_missions``: only where it pays, never turning one back)."""
        if self.params.tighten_interval_s <= 0 or now_s - self.last_tighten_t < self.params.tighten_interval_s:
            return []
        self.last_tighten_t = now_s
        out = tighten.shorter_missions(self, flying, d.alerts)
        for r in out:
            self.replanned_at[r.sysid] = now_s
        if out:
            d.replanned = True
            self.replans += 1
            d.notes.append(f"tighten: shorter paths for {sorted(r.sysid for r in out)} round zones {_zones_text(self.zones)}")
        return out

    def request(self, v: VehicleView, path: Array, reason: str, zones: list[Any], alerts: list[str]) -> MissionRequest | None:
        """The mission for ``path``, if it passes the safety checks and is new; else None
        (or the safe fallback, when the mission it has runs into a zone)."""
        here = np.array([v.x, v.y])
        problems = safety.check_plan(np.vstack([here, path]), zones, self.params.geofence)
        old = self.remaining(v)
        if problems:
            alerts.append(f"plan for sysid {v.sysid} not sent: {'; '.join(problems)}")
            if old is None or not planner.path_threatened(here, old, zones):
                return None  # it keeps the mission it has (safe), or none yet
            path, reason = safe_fallback(v.sysid, (v.x, v.y), zones, self.params.plan_pad_m, self.params.geofence,
                                         alerts, f"its mission enters a zone; the new one: {problems[0]}")
            if path is None:
                return None
        elif reason not in OPERATOR_REASONS and reason != "initial" and old is not None and same_path(old, path):
            return None
        self.paths[v.sysid] = path
        self.versions[v.sysid] = self.versions.get(v.sysid, 0) + 1
        return MissionRequest(v.sysid, [(float(x), float(y)) for x, y in path], reason, self.versions[v.sysid])

    def _note_arrivals(self, vehicles: list[VehicleView]) -> None:
        for v in vehicles:
            g = self.goals.get(v.sysid)
            if g is not None and not v.lost and math.dist((v.x, v.y), g) <= self.params.arrive_radius_m:
                self.arrived.add(v.sysid)


def _zones_text(zones: list[Any]) -> str:
    """Zones for a log line: ``[(x, y) r m, ...]``."""
    return "[" + ", ".join(f"({z.x:.0f}, {z.y:.0f}) r {z.radius_m:.0f} m" for z in zones) + "]"
