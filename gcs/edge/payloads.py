"""The zenoh JSON payloads (DESIGN: "Zenoh keys"), as pydantic models.

Every document carries ``schema`` (``antijam/<kind>/<version>``) and ``t`` (vehicle,
that is simulated, seconds). The GCS builds them from the plain values of
``gcs.edge.sink`` at the edge; ``antijam watch`` and any other subscriber validates them
with ``parse_payload``. A field added or changed bumps the version in ``schema``.

No number in a payload is NaN or infinite (``allow_inf_nan=False``; JSON's ``NaN`` and
``Infinity`` and an overflowing ``1e400`` are refused), and positions and speeds lie
within ``MAX_ABS_M`` and ``MAX_SPEED_MPS``: a peer's telemetry feeds the tracker, where one
NaN row once made every tick raise (issue 13).

Keys (``<swarm>`` defaults to ``default``):

- ``antijam/<swarm>/vehicle/<sysid>/telemetry``  -> ``Telemetry``
- ``antijam/<swarm>/vehicle/<sysid>/plan``       -> ``Plan``
- ``antijam/<swarm>/jammer/estimate``            -> ``EstimatePayload``
- ``antijam/<swarm>/status``                     -> ``Status``
- ``antijam/<swarm>/alive/gcs``, ``antijam/<swarm>/alive/vehicle/<sysid>``: liveliness
  tokens (no payload).
"""
from __future__ import annotations

import json
import math
from typing import Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gcs.edge.sink import PlanReport, StatusReport, VehicleReport
from models.estimator.snapshot import Estimate

TELEMETRY_SCHEMA = "antijam/telemetry/1"
PLAN_SCHEMA = "antijam/plan/1"
ESTIMATE_SCHEMA = "antijam/estimate/1"
STATUS_SCHEMA = "antijam/status/1"
# Bounds on what a payload may say: half the equator (m, local east or north), a ceiling above
# home (m), a speed no multirotor reaches (m/s), a change of P no window measures (1/s).
MAX_ABS_M = 2.1e7
MAX_ALT_M = 1e5
MAX_SPEED_MPS = 1e3
MAX_DPDT = 1e4
_STRICT = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PayloadError(ValueError):
    """A payload that is not one of ours; the message is one line naming the key and why."""


class _Payload(BaseModel):
    model_config = _STRICT

    t: float = Field(description="vehicle (simulated) time of the data (s)")

    def to_json(self) -> bytes:
        """Compact UTF-8 JSON, as published."""
        return self.model_dump_json(by_alias=True).encode("utf-8")


class Telemetry(_Payload):
    """One vehicle as the GCS knows it."""

    schema_: Literal["antijam/telemetry/1"] = Field(TELEMETRY_SCHEMA, alias="schema")
    sysid: int = Field(ge=1, le=255, description="MAVLink system id")
    x: float = Field(ge=-MAX_ABS_M, le=MAX_ABS_M, description="local east (m)")
    y: float = Field(ge=-MAX_ABS_M, le=MAX_ABS_M, description="local north (m)")
    alt_m: float = Field(ge=-MAX_ALT_M, le=MAX_ALT_M, description="altitude above home (m)")
    lat: float = Field(ge=-90, le=90, description="latitude (deg)")
    lon: float = Field(ge=-180, le=180, description="longitude (deg)")
    vx: float = Field(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS, description="velocity east (m/s)")
    vy: float = Field(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS, description="velocity north (m/s)")
    p: float = Field(ge=0, le=1, description="measured disruption P")
    dpdt: float = Field(ge=-MAX_DPDT, le=MAX_DPDT, description="dP/dt (1/s)")
    p_source: str = Field(description='"reported" (JAM_P) or "link-loss" (sequence gaps)')
    link: Literal["ok", "degraded", "lost"] = Field(description="link state")
    link_loss: float = Field(ge=0, le=1, description="share of packets lost, from sequence numbers")
    rtt_s: float | None = Field(None, ge=0, description="round-trip time of the link (s), when measured")
    mode: str = Field(description="flight mode")
    armed: bool
    mission_seq: int = Field(description="current mission item")
    mission_count: int = Field(ge=0, description="items in the vehicle's mission")
    mission_progress: float = Field(ge=0, le=1, description="mission_seq / (mission_count - 1); 0 with no mission")


class Plan(_Payload):
    """One vehicle's current plan."""

    schema_: Literal["antijam/plan/1"] = Field(PLAN_SCHEMA, alias="schema")
    sysid: int = Field(ge=1, le=255)
    waypoints: list[tuple[float, float]] = Field(description="(x east, y north) local metres")
    reason: str = Field(description='why it was made: "initial", "replan", "regroup", ...')
    uploaded: bool = Field(description="the vehicle acknowledged the mission")


class JammerPayload(BaseModel):
    """One estimated jammer with its uncertainty."""

    model_config = _STRICT

    x: float = Field(description="local east (m)")
    y: float = Field(description="local north (m)")
    A: float = Field(gt=0, lt=1, description="strength A in P = k*A**r")
    r_tau_m: float = Field(ge=0, description="danger radius (m)")
    pos_std_m: float = Field(ge=0, description="1-sigma position uncertainty, larger axis (m)")
    r_tau_std_m: float = Field(ge=0, description="1-sigma danger-radius uncertainty (m)")
    cov_xy: tuple[tuple[float, float], tuple[float, float]] = Field(description="position covariance (m^2)")


class EstimatePayload(_Payload):
    """The jammer estimate: jammers most confident first."""

    schema_: Literal["antijam/estimate/1"] = Field(ESTIMATE_SCHEMA, alias="schema")
    jammers: list[JammerPayload]
    informative: bool = Field(description="False when no vehicle measured any loss")


class FanoutStats(BaseModel):
    """How the fan-out itself is doing (measured by the GCS's zenoh sink)."""

    model_config = _STRICT

    published: int = Field(ge=0, description="samples put since start")
    call_us_mean: float = Field(ge=0, description="mean time of a sink call on the control thread (us)")
    call_us_max: float = Field(ge=0, description="longest sink call on the control thread (us)")
    telemetry_hz: float = Field(ge=0, description="measured telemetry puts per second per vehicle")


class Status(_Payload):
    """The swarm at one control tick."""

    schema_: Literal["antijam/status/1"] = Field(STATUS_SCHEMA, alias="schema")
    tick: int = Field(ge=0)
    vehicles: int = Field(ge=0)
    lost: list[int]
    reached: list[int]
    uploads: dict[str, int]
    tick_ms: float = Field(ge=0, description="duration of the control tick (ms)")
    alerts: list[str] = Field(description='the newest alerts, one line each, e.g. a plan refused by the safety checks: '
                              '"plan for sysid 3 not sent: waypoint 1 (150.0, 0.0) is outside the geofence"')
    counters: dict[str, int]
    fanout: FanoutStats | None = None
    held: bool = Field(False, description="the operator's hold is on")
    target: tuple[float, float] | None = Field(None, description="formation target now, (x east, y north) local m")


AnyPayload = Union[Telemetry, Plan, EstimatePayload, Status]
_BY_SCHEMA: dict[str, type[_Payload]] = {
    TELEMETRY_SCHEMA: Telemetry,
    PLAN_SCHEMA: Plan,
    ESTIMATE_SCHEMA: EstimatePayload,
    STATUS_SCHEMA: Status,
}


def _finite(v: float, default: float = 0.0) -> float:
    return float(v) if math.isfinite(v) else default


def telemetry_from(r: VehicleReport) -> Telemetry:
    """The telemetry payload of one vehicle report."""
    progress = r.mission_seq / (r.mission_count - 1) if r.mission_count > 1 else 0.0
    return Telemetry(
        t=r.t, sysid=r.sysid, x=r.x, y=r.y, alt_m=r.alt_m, lat=r.lat, lon=r.lon, vx=r.vx, vy=r.vy,
        p=min(max(r.p, 0.0), 1.0), dpdt=min(max(_finite(r.dpdt), -MAX_DPDT), MAX_DPDT), p_source=r.p_source, link=r.link,
        link_loss=min(max(r.link_loss, 0.0), 1.0), rtt_s=r.rtt_s, mode=r.mode, armed=r.armed,
        mission_seq=r.mission_seq, mission_count=r.mission_count,
        mission_progress=min(max(progress, 0.0), 1.0),
    )


def plan_from(p: PlanReport) -> Plan:
    """The plan payload of one plan report."""
    wps = [(float(x), float(y)) for x, y in p.waypoints]
    return Plan(t=p.t, sysid=p.sysid, waypoints=wps, reason=p.reason, uploaded=p.uploaded)


def estimate_from(t: float, e: Estimate) -> EstimatePayload:
    """The estimate payload of an estimator's output at vehicle time ``t`` (s)."""
    jammers = []
    for j in e.jammers:
        c = [[_finite(float(v), 1e12) for v in row] for row in j.cov_xy]
        jammers.append(JammerPayload(
            x=j.x, y=j.y, A=j.A, r_tau_m=max(j.r_tau_m, 0.0), pos_std_m=_finite(j.pos_std_m, 1e6),
            r_tau_std_m=_finite(j.r_tau_std_m, 1e6), cov_xy=((c[0][0], c[0][1]), (c[1][0], c[1][1])),
        ))
    return EstimatePayload(t=t, jammers=jammers, informative=e.informative)


def status_from(s: StatusReport, fanout: FanoutStats | None = None) -> Status:
    """The status payload of one status report, with the fan-out's own figures."""
    return Status(
        t=s.t, tick=s.tick, vehicles=s.vehicles, lost=list(s.lost), reached=list(s.reached),
        uploads=dict(s.uploads), tick_ms=max(s.tick_ms, 0.0), alerts=list(s.alerts),
        counters=dict(s.counters), fanout=fanout, held=s.held, target=s.target,
    )


def parse_payload(key: str, data: bytes) -> AnyPayload:
    """Validate a published document; ``PayloadError`` names the key and the first problem."""
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise PayloadError(f"{key}: not JSON: {e}") from None
    if not isinstance(doc, dict):
        raise PayloadError(f"{key}: not a JSON object")
    model = _BY_SCHEMA.get(str(doc.get("schema")))
    if model is None:
        raise PayloadError(f"{key}: unknown schema {doc.get('schema')!r}")
    try:
        return model.model_validate(doc)  # type: ignore[return-value]
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(p) for p in e["loc"]) or "(top level)"
        raise PayloadError(f"{key}: {where}: {e['msg']}") from None


def to_document(p: AnyPayload) -> dict:
    """The payload as the JSON object published (``schema`` spelled as such)."""
    return p.model_dump(mode="json", by_alias=True)
