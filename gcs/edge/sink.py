"""What the GCS hands to its observers (zenoh fan-out, the .tlog, figures, the demo report).

The service calls every sink it was given on its own thread, so a sink must return
at once (queue the work, never block on the network). These are plain values; the
zenoh payload models (gcs/edge/payloads.py) are built from them at the edge.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from models.estimator.snapshot import Estimate


@dataclass(frozen=True)
class VehicleReport:
    """The GCS's latest knowledge of one vehicle. Times are vehicle (simulated) seconds."""

    sysid: int
    t: float
    x: float  # local metres, east
    y: float  # local metres, north
    alt_m: float
    lat: float
    lon: float
    vx: float  # m/s east
    vy: float  # m/s north
    p: float  # measured disruption P in [0, 1]
    dpdt: float  # 1/s
    p_source: str  # "reported" (JAM_P) or "link-loss" (MAVLink sequence gaps)
    link: str  # "ok" | "degraded" | "lost"
    mode: str
    armed: bool
    mission_seq: int  # current mission item
    mission_count: int  # items in the vehicle's mission
    link_loss: float = 0.0  # share of packets lost, from sequence numbers
    rtt_s: float | None = None


@dataclass(frozen=True)
class PlanReport:
    """One vehicle's current plan: waypoints in local metres, and why it was made."""

    sysid: int
    t: float
    waypoints: list[tuple[float, float]]
    reason: str  # "initial" | "replan" | "regroup" | ...
    uploaded: bool


@dataclass(frozen=True)
class StatusReport:
    """The swarm at one control tick."""

    t: float
    tick: int
    vehicles: int
    lost: list[int]
    reached: list[int]
    uploads: dict[str, int]  # "done", "retries", "failed", "in_flight"
    tick_ms: float
    alerts: list[str] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)  # e.g. bad frames dropped
    held: bool = False  # the operator's hold is on (every vehicle in LOITER)
    target: tuple[float, float] | None = None  # the formation target now (local m)


class Sink(Protocol):
    """An observer of the GCS. Every method must return promptly."""

    def on_telemetry(self, report: VehicleReport) -> None: ...

    def on_estimate(self, t: float, estimate: Estimate) -> None: ...

    def on_plan(self, plan: PlanReport) -> None: ...

    def on_status(self, status: StatusReport) -> None: ...

    def on_mavlink(self, raw: bytes, wall_time: float, outgoing: bool) -> None:
        """Every MAVLink frame sent or received, as bytes (for the .tlog)."""
        ...

    def close(self) -> None: ...
