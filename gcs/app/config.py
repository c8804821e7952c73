"""The ground-control service's configuration: a pydantic model read from TOML.

Built at the edge (``antijam gcs --config FILE``, ``antijam demo``) and handed to the
service as plain values. Unknown keys are errors. Every field can be overridden from
the environment: ``ANTIJAM_GCS_<FIELD>`` for a top-level field and
``ANTIJAM_GCS_<SECTION>__<FIELD>`` for a nested one (``ANTIJAM_GCS_ZENOH__MODE=client``,
``ANTIJAM_GCS_LOOP_HZ=4``); values are read as TOML values (``true``, ``2.5``,
``["udpout:127.0.0.1:14540"]``) and fall back to plain strings. Every problem becomes
one ``ConfigError`` line naming the file or variable, the field and the reason.
"""
from __future__ import annotations

import json
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from gcs.edge.keys import SigningKeyError, load_swarm_key
from gcs.edge.link import LinkSigning
from gcs.protocol.signing import KEY_ENV
from models.world.formation import FORMATIONS
from models.world.scenario import LOCAL_LIMIT_M, MAX_FLIGHT_ALT_M, MAX_RADIUS_M, HomeModel, PointModel, Scenario, read_table

ENV_PREFIX = "ANTIJAM_GCS_"

# Connection-string schemes pymavlink's mavlink_connection understands that make sense
# for a ground station (a bare device path or COMx is a serial port).
_SCHEMES = ("udpout:", "udpin:", "udp:", "udpbcast:", "tcp:", "tcpin:", "serial:")


class ConfigError(ValueError):
    """A GCS configuration that cannot be used; one line naming where and why."""


class _Strict(BaseModel):
    # NaN and infinity are refused everywhere (issue 13 item 14): "nan" compares false
    # with every bound, and an infinite timeout or margin switches a safety off
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class EndpointModel(_Strict):
    """One MAVLink connection. Several vehicles may share one; several may lead to one vehicle."""

    url: str = Field(description="pymavlink connection string: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, /dev/ttyUSB0[,BAUD]")
    name: str | None = Field(None, description="label used in logs and alerts (default: the url)")
    baud: int = Field(57600, gt=0, description="serial baud rate (serial devices only)")
    require_signing: bool | None = Field(None, description="refuse unsigned MAVLink on this link (default: the global require_signing)")

    @field_validator("url")
    @classmethod
    def _known_scheme(cls, v: str) -> str:
        v = v.strip()
        if not v:
            raise ValueError("empty connection string")
        if v.startswith(_SCHEMES) or v.startswith("/") or v.upper().startswith("COM"):
            return v
        raise ValueError(f"unknown connection string {v!r}; use udpout:, udpin:, tcp:, or a serial device path")

    @property
    def label(self) -> str:
        return self.name or self.url


class GeofenceModel(_Strict):
    """A box in the local frame no planned waypoint may leave (metres)."""

    min_x: float = Field(-1000.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="west edge (m)")
    max_x: float = Field(1000.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="east edge (m)")
    min_y: float = Field(-1000.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="south edge (m)")
    max_y: float = Field(1000.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="north edge (m)")
    max_alt_m: float = Field(120.0, gt=0, le=MAX_FLIGHT_ALT_M, description="ceiling above home (m)")

    @model_validator(mode="after")
    def _not_inverted(self) -> GeofenceModel:
        if not self.min_x < self.max_x:
            raise ValueError(f"min_x ({self.min_x:g}) must be less than max_x ({self.max_x:g})")
        if not self.min_y < self.max_y:
            raise ValueError(f"min_y ({self.min_y:g}) must be less than max_y ({self.max_y:g})")
        return self


class ZenohModel(_Strict):
    """Fan-out over Eclipse Zenoh (DESIGN "Zenoh keys")."""

    enabled: bool = Field(True, description="publish telemetry, plans, estimates and status")
    mode: Literal["peer", "client"] = Field("peer", description="zenoh session mode")
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"], description="endpoints to listen on")
    connect: list[str] = Field(default_factory=list, description="endpoints (routers/peers) to connect to")
    multicast_scouting: bool = Field(False, description="zenoh multicast scouting")


class OperatorModel(_Strict):
    """Operator commands over zenoh (``antijam command``; gcs.edge.operator_channel, gcs.app.orders).

    A command is accepted only when signed (HMAC-SHA256) with the swarm key: the same key
    MAVLink signing uses (``signing_key_file``, else ``$ANTIJAM_SWARM_KEY`` or
    ``$ANTIJAM_SWARM_PASSPHRASE``); without a key every command is refused. Needs the
    zenoh fan-out (``zenoh.enabled``)."""

    enabled: bool = Field(True, description="serve antijam/<swarm>/command (set-target, hold, resume, abort)")
    log_file: str | None = Field(None, description="append every command and its outcome to this JSON-lines file "
                                 "(always also one line on stderr); never holds the key or the mac")


class RadioSenseModel(_Strict):
    """What the GCS assumes of the vehicles' telemetry radios (models.estimator.interference, docs/WORLDS.md)."""

    noise_floor_dbm: float = Field(-112.0, ge=-150, le=-50, description="the radios' quiet-channel noise floor (dBm): "
                                   "-174 dBm/Hz over a ~250 kHz SiK channel plus ~8 dB noise figure")
    fail_sinr_prior_db: float = Field(10.0, ge=-10, le=40, description="prior SINR at which a link loses p_tau of its "
                                      "frames (dB), learned in flight from loss vs measured SINR; conservative: FSK needs ~10 dB")
    margin_db: float = Field(0.0, ge=0, le=20, description="the interference zone is where SINR is below the failure SINR + this (dB)")
    cliff_db: float = Field(3.0, ge=0, le=20, description="wherever a radio measured its SINR within this of the failure SINR "
                            "is inside the danger zone, whatever the fitted zone says (dB)")
    blind_speed_mps: float = Field(2.5, gt=0, le=50, description="cruise while only link loss can tell where a jammer is "
                                   "(no JAM_P, no RADIO_STATUS): a loss cliff is seen once loss begins (m/s)")


class GcsConfig(_Strict):
    endpoints: list[EndpointModel] = Field(default_factory=list, description="MAVLink connections to open")
    swarm: str = Field("default", pattern=r"^[A-Za-z0-9_\-]+$", description="swarm name in zenoh keys")
    vehicles: int | None = Field(None, ge=1, le=250, description="vehicles to wait for before the first plan (default: all seen after discovery_s)")
    swarm_size: int | None = Field(None, ge=1, le=250, description="vehicles in the whole formation when this GCS flies one part of a larger swarm whose other parts "
                                   "it hears over zenoh (gcs.edge.peers); slots go by global sysid order (default: the vehicles this GCS flies)")
    discovery_s: float = Field(3.0, gt=0, le=600, description="wall seconds to wait for vehicles when `vehicles` is not given (s)")
    home: HomeModel = Field(default_factory=HomeModel, description="origin of the local frame; alt_m is the flight altitude "
                            "(of the lowest layer: `altitude_layers`)")
    altitude_layers: int = Field(8, ge=1, le=64, description="vehicles fly in this many altitude layers, `layer_m` apart, by sysid "
                                 "(sysid s at home.alt_m + layer_m * ((s - 1) mod layers)): two vehicles whose paths meet pass "
                                 "one above the other (1: every vehicle at home.alt_m)")
    layer_m: float = Field(3.0, ge=0, le=30, description="vertical distance between two altitude layers (m)")
    target: PointModel = Field(default_factory=lambda: PointModel(x=300.0, y=0.0), description="formation centre at the target (m)")
    formation: Literal[FORMATIONS] = Field("triangle", description="formation at the target")  # type: ignore[valid-type]
    spacing_m: float = Field(10.0, gt=0, le=1000, description="distance between neighbours in formation (m)")
    comm_range_m: float = Field(20.0, gt=0, le=MAX_RADIUS_M, description="maximum inter-vehicle communication range d (m)")
    p_tau: float = Field(0.5, gt=0, lt=1, description="loss threshold P_tau")
    k: float = Field(1.0, gt=0, le=1, description="jamming model constant k")
    loop_hz: float = Field(2.0, gt=0, le=50, description="control loop rate in vehicle time (Hz)")
    avoidance: bool = Field(True, description="plan around the estimated danger zone (false: fly straight)")
    margin_m: float = Field(4.0, ge=0, le=1000, description="fixed margin added to the estimated danger radius (m)")
    margin: float = Field(1.0, ge=0.25, le=4.0, description="the safety trade (docs/PATHS.md): scales the fixed margin, the "
                          "uncertainty multiple and the plan pad together; below 1 flies shorter paths and keeps less clearance")
    sigma_margin: float = Field(2.0, ge=0, le=100, description="extra margin per standard deviation of the estimate (m/m)")
    radio: RadioSenseModel = Field(default_factory=RadioSenseModel)
    max_jammers: int = Field(2, ge=1, le=8, description="jammers the tracker may report")
    speed_mps: float = Field(5.0, gt=0, le=50, description="the cruise the GCS plans for and tells every vehicle "
                             "(DO_CHANGE_SPEED, gcs.fleet.speed); a vehicle measured faster is planned at its measured speed (m/s)")
    command_speed: bool = Field(True, description="tell the vehicles the cruise (false: they fly their own, e.g. "
                                "ArduCopter WPNAV_SPEED; it is measured and planned with)")
    heartbeat_timeout_s: float = Field(3.0, gt=0, le=600, description="wall seconds of silence before a vehicle is lost (s)")
    telemetry_hz: float = Field(10.0, gt=0, le=50, description="position stream rate requested (Hz)")
    geofence: GeofenceModel | None = Field(None, description="box the plans must stay inside (none: no fence)")
    zenoh: ZenohModel = Field(default_factory=ZenohModel)
    operator: OperatorModel = Field(default_factory=OperatorModel, description="operator commands over zenoh")
    tlog: str | None = Field(None, description="write every MAVLink frame to this .tlog file")
    source_system: int = Field(255, ge=1, le=255, description="the GCS's own MAVLink system id")
    signing_key_file: str | None = Field(None, description="MAVLink 2 signing key file (64 hex digits or 32 raw bytes); "
                                         "default: $ANTIJAM_SWARM_KEY or $ANTIJAM_SWARM_PASSPHRASE; with a key all frames sent are signed")
    require_signing: bool = Field(False, description="refuse unsigned, wrongly signed and replayed MAVLink on every link (needs a key)")
    signing_link_id: int = Field(0, ge=0, le=255, description="link id stamped into outgoing signatures")

    @model_validator(mode="after")
    def _under_the_ceiling(self) -> GcsConfig:
        """The flight altitude under the geofence's ceiling: the plans' checks see only x and y.
        (A target outside the fence is left to them: its plans are refused with an alert.)"""
        f = self.geofence
        if f is not None and self.home.alt_m > f.max_alt_m:
            raise ValueError(f"home.alt_m ({self.home.alt_m:g} m) is above geofence.max_alt_m ({f.max_alt_m:g} m)")
        top = self.home.alt_m + self.layer_m * (self.altitude_layers - 1)
        ceiling = min(f.max_alt_m if f is not None else MAX_FLIGHT_ALT_M, MAX_FLIGHT_ALT_M)
        if top > ceiling:
            raise ValueError(f"the top altitude layer (home.alt_m + layer_m * (altitude_layers - 1) = {top:g} m) is above "
                             f"{'geofence.max_alt_m' if f is not None else 'the ceiling'} ({ceiling:g} m)")
        return self


def _format_error(where: str, err: ValidationError) -> str:
    e = err.errors()[0]
    field = ".".join(str(p) for p in e["loc"]) or "(top level)"
    msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"].removeprefix("Value error, ")
    more = f" (and {err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{where}: {field}: {msg}{more}"


def _env_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _apply_env(data: dict[str, Any], env: Mapping[str, str]) -> tuple[dict[str, Any], list[str]]:
    """Overlay ``ANTIJAM_GCS_*`` variables onto ``data``; returns the data and the names used."""
    out = json.loads(json.dumps(data))
    used = []
    for name in sorted(env):
        if not name.startswith(ENV_PREFIX):
            continue
        path = name[len(ENV_PREFIX):].lower().split("__")
        node = out
        for key in path[:-1]:
            child = node.get(key)
            if not isinstance(child, dict):
                child = {}
                node[key] = child
            node = child
        value = _env_value(env[name])
        if path == ["endpoints"] and isinstance(value, list):
            value = [v if isinstance(v, dict) else {"url": v} for v in value]
        node[path[-1]] = value
        used.append(name)
    return out, used


def parse_config(data: dict[str, Any], where: str = "<config>", env: Mapping[str, str] | None = None) -> GcsConfig:
    """Validate a config document (already parsed), with environment overrides applied."""
    env = os.environ if env is None else env
    merged, used = _apply_env(data, env)
    try:
        cfg = GcsConfig.model_validate(merged)
    except ValidationError as err:
        field0 = ".".join(str(p) for p in err.errors()[0]["loc"])
        hits = [n for n in used if n[len(ENV_PREFIX):].lower().replace("__", ".") in field0]
        raise ConfigError(_format_error(hits[0] if hits else where, err)) from None
    try:
        link_signing(cfg, env)  # a bad or missing key is an error now, not when the links open
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    return cfg


def load_config(path: str | Path | None, env: Mapping[str, str] | None = None) -> GcsConfig:
    """Read a TOML (or ``.json``) config file; ``None`` means defaults plus the environment."""
    if path is None:
        return parse_config({}, "<defaults>", env)
    return parse_config(read_table(path, ConfigError), str(Path(path)), env)


def config_for_scenario(scenario: Scenario, base_port: int, **overrides: Any) -> GcsConfig:
    """The config ``antijam demo`` gives its GCS: one ``udpout`` endpoint per stub vehicle.

    Only what a ground station may know comes from the scenario (home, target, formation,
    thresholds); the jammers never do.
    """
    n = scenario.swarm.vehicles
    data: dict[str, Any] = {
        "endpoints": [{"url": f"udpout:127.0.0.1:{base_port + i}"} for i in range(n)],
        "vehicles": n,
        "home": scenario.home.model_dump(),
        "target": scenario.target.model_dump(),
        "formation": scenario.swarm.formation,
        "spacing_m": scenario.swarm.spacing_m,
        "comm_range_m": scenario.world.comm_range_m,
        "p_tau": scenario.world.p_tau,
        "k": scenario.world.k,
        # not the scenario's swarm speed: that is the vehicles' own default cruise (ArduCopter's
        # WPNAV_SPEED); the GCS plans for its own cruise and tells the vehicles (gcs.fleet.speed)
        # positions at 5 Hz serve a 2 Hz control loop; at --speed 10 that is still 50 Hz
        # of wall time per vehicle, and every message costs the GCS's one thread (10 Hz, more
        # frames for the loss sensor, flew worse on a loaded machine)
        "telemetry_hz": 5.0,
    }
    data.update(overrides)
    return parse_config(data, "<demo>", env={})


def link_signing(cfg: GcsConfig, env: Mapping[str, str] | None = None) -> LinkSigning | None:
    """The links' signing setup: the swarm key (file, else environment) and where it is required.

    None when no key is configured and none is required; raises ``ConfigError`` (naming the
    file or variable, never the key) for a bad key or a requirement without one."""
    env = os.environ if env is None else env
    try:
        key = load_swarm_key(cfg.signing_key_file, env)
    except SigningKeyError as e:
        raise ConfigError(f"signing_key_file: {e}") from None
    required = {ep.label: ep.require_signing for ep in cfg.endpoints if ep.require_signing is not None}
    if key is None:
        if cfg.require_signing or any(required.values()):
            raise ConfigError(f"require_signing: no key: set signing_key_file or ${KEY_ENV}")
        return None
    return LinkSigning(key, cfg.require_signing, required, cfg.signing_link_id)


def config_schema() -> str:
    """The JSON Schema of the GCS config file."""
    return json.dumps(GcsConfig.model_json_schema(), indent=2)
