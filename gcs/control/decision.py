"""The controller's vocabulary: its parameters, what it sees of a vehicle, what it decides.

Plain dataclasses shared by the controller (``gcs.control.controller``), the station that
feeds it (``gcs.fleet.station``) and the benchmarks: ``ControlParams`` (the config as
plain values), ``VehicleView`` (one vehicle as a tick sees it), ``LossTrend`` (its link's
loss over the last windows, ``gcs.fleet.loss``), ``MissionRequest`` (a mission to upload),
``SpeedOrder`` (the cruise the swarm is told, ``gcs.control.caution``) and ``Decision``
(what one tick decided).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

from models.estimator.snapshot import Estimate, Snapshot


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
    # ... of which a zone far from every vehicle gets this share (gcs.control.zones; 1: all of it):
    # none beyond ``ZoneParams.far_m`` of its core, all of it within ``near_m``. 0 since session 16:
    # with a safe vehicle never inside a zone it flew 2-3 points shorter on both reported sweeps
    # (docs/PATHS.md, eighth pass); before that, zones growing back onto a near swarm sent it in loops.
    far_sigma_share: float = 0.0
    # Estimates less certain than this are not turned into zones (m, position std).
    max_zone_std_m: float = 60.0
    geofence: Any = None
    arrive_radius_m: float = 3.0
    # Paths keep this far outside the zones, so a zone may grow or move this much before
    # it threatens them (the re-planning hysteresis, m).
    plan_pad_m: float = 6.0
    # A path is acted on when it enters a zone within this of flying (m, the reaction
    # distance added; 0, the default: anywhere, every zone grown by the reaction distance).
    # A horizon leaves far, early zones to shrink (gcs.control.threats), but the estimator
    # places a weak jammer only from close by: sweeps flew into 9 m jammers with it.
    threat_horizon_m: float = 0.0
    # ... but only while every vehicle measures P below this share of P_tau.
    far_p_share: float = 0.3
    # The part of the reaction distance the plan pad is taken to cover (m; None: ``plan_pad_m``):
    # zones grow by the rest. 0 (all of it) by default: None flew 1.5 % shorter in the closed loop
    # but was not shown safe on a real sweep (docs/PATHS.md).
    reaction_covered_m: float | None = 0.0
    # A vehicle keeps the side it goes round a zone on while the zone's centre stays near its
    # straight line (gcs.control.lanes.KEEP_SIDE_SHARE): no flip-flop as early estimates move.
    # Off by default: on a quiet sweep with it and the 5 m / 2 % tightening the worst vehicle
    # flew 2.23 times its optimum against 1.55 without (docs/PATHS.md).
    keep_sides: bool = False
    # Extra clearance per vehicle ranked further out beside a zone: the separation kept
    # between nested detours so they do not cross (m; None: comm_range_m / 5).
    lane_m: float | None = None
    # Every this often (vehicle s) the swarm is planned afresh; a vehicle whose new path is
    # shorter by tighten_gain_m and tighten_share of what is left gets it (gcs.control.tighten).
    # An upload costs a few messages; 2 m is 0.4 s of flight. 10 m and 5 % (before session 7)
    # left paths planned round early, wide zones in place: sweep --n 20 --seed 1, one run each,
    # 1.160 -> 1.140 pooled, worst vehicle 1.557 -> 1.461, time ratio 1.44 -> 1.36 (docs/PATHS.md).
    tighten_interval_s: float = 2.0
    tighten_gain_m: float = 2.0
    tighten_share: float = 0.005
    # Arcs round a zone turn at most this much between waypoints (deg): fewer items.
    arc_step_deg: float = 40.0
    # A vehicle is re-planned at most this often (vehicle s), and the whole swarm's
    # non-urgent re-plans (goal freed) at most every ``min_replan_interval_s``.
    min_urgent_interval_s: float = 1.0
    min_replan_interval_s: float = 2.0
    # The swarm's cruise while only link loss can tell where danger is (m/s, gcs.control.caution).
    blind_speed_mps: float = 2.5
    p_tau: float = 0.5
    # Vehicles in the whole formation when this GCS flies one part of the swarm (gcs.edge.peers).
    swarm_size: int | None = None


@dataclass(frozen=True)
class LossTrend:
    """One vehicle's link loss (frames lost, frames sent) over three spans of vehicle time
    that end now: ``recent`` (the newest ``gcs.fleet.loss.RISE_S``), ``before`` (the span
    before it) and ``base`` (the rest of the last minute: its far-field baseline)."""

    recent: tuple[int, int] = (0, 0)
    before: tuple[int, int] = (0, 0)
    base: tuple[int, int] = (0, 0)

    @staticmethod
    def share(counts: tuple[int, int]) -> float:
        """Lost over sent (0 with nothing sent)."""
        return counts[0] / counts[1] if counts[1] > 0 else 0.0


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
    loss: LossTrend | None = None  # its link's loss by window (None: not measured from the link)


@dataclass
class MissionRequest:
    """Upload these waypoints (local metres, excluding the current position) to one vehicle."""

    sysid: int
    waypoints: list[tuple[float, float]]
    reason: str  # "initial" | "replan" | "operator" | "abort" | "safe-stop"
    version: int
    urgent: bool = False  # its mission runs into a zone: reposition it first


@dataclass(frozen=True)
class SpeedOrder:
    """Tell the swarm this cruise (m/s; None: back to the planned one), and why; ``per_vehicle``: each
    vehicle's own (sysid -> m/s, ``speed_mps`` their least), where each gets the speed its own radio allows."""

    speed_mps: float | None
    reason: str
    per_vehicle: dict[int, float] | None = None


@dataclass
class Decision:
    """What one tick decided."""

    t: float
    estimate: Estimate | None = None
    zones: list[Any] = field(default_factory=list)
    uploads: list[MissionRequest] = field(default_factory=list)
    alerts: list[str] = field(default_factory=list)
    replanned: bool = False
    speed: SpeedOrder | None = None  # a new cruise for the swarm (caution began or ended)
    notes: list[str] = field(default_factory=list)  # what it decided and why, for the log
