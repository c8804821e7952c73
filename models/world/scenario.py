"""The scenario file (DESIGN: "Scenario file"): a pydantic model with the paper's values as defaults.

TOML or JSON. Unknown keys are errors. Coordinates are metres in the local frame
(x east, y north) around ``home``. ``load_scenario`` turns every problem into one
``ScenarioError`` line naming the file, the field and the reason.

Jammers follow one of two laws, per jammer (``model``; old files are all ``paper``)::

    [[jammers]]                  # the paper's P = k A**r: give A or r_tau_m
    x = 150.0
    y = 4.0
    r_tau_m = 20.0

    [[jammers]]                  # loss logistic in SINR (models.world.sinr)
    model = "sinr"
    x = 150.0
    y = 4.0
    r50_m = 25.0                 # its nominal 50 %-loss contour (or tx_dbm = ...)
    shadow_sigma_db = 2.0        # log-normal shadowing, default 2 dB
    shadow_corr_m = 30.0         # its exponential correlation distance, default 30 m

    [world.link]                 # the sinr world's link budget; defaults in LinkModel
    path_loss_exp = 2.5

A sinr jammer whose ``r50_m`` lies beyond the GCS link's own range is refused (no jammer
power can make it). ``radio.report_jam_p = false`` makes the stub's vehicles send only what
ArduPilot and PX4 send: no NAMED_VALUE_FLOAT JAM_P / JAM_N.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from models.world.formation import FORMATIONS
from models.world.jamming import Jammer, strength_for_radius
from models.world.sinr import LinkBudget, SinrJammer, tx_for_r50


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message is one line naming where and why."""


# Physical bounds (issue 13 item 14): every number is finite (allow_inf_nan=False) and
# inside what the local flat-earth frame and the simulation can carry.
LOCAL_LIMIT_M = 100_000.0  # the local frame's reach from home (m): flat-earth error ~0.1 %
MAX_LAT_DEG = 85.0  # the local frame breaks down at the poles (metres per degree of longitude -> 0)
MAX_FLIGHT_ALT_M = 500.0  # above home
MAX_RADIUS_M = 10_000.0  # a danger radius or radio range
SEED_MAX = 2**32 - 1  # numpy's SeedSequence takes non-negative integers
SHADOW_SIGMA_DB = 2.0  # a sinr jammer's shadowing when the file does not say (dB)
SHADOW_CORR_M = 30.0  # and its correlation distance (m)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class HomeModel(_Strict):
    lat: float = Field(36.3725, ge=-MAX_LAT_DEG, le=MAX_LAT_DEG, description="home latitude (deg)")
    lon: float = Field(127.3604, ge=-180, le=180, description="home longitude (deg)")
    alt_m: float = Field(30.0, ge=2.0, le=MAX_FLIGHT_ALT_M, description="flight altitude above home (m)")


class LinkModel(_Strict):
    """The radio link of the ``sinr`` jammers' world (models.world.sinr; defaults: a 100 mW 915 MHz telemetry radio)."""

    gcs_x: float = Field(0.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="the GCS antenna, x east (m; home)")
    gcs_y: float = Field(0.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="the GCS antenna, y north (m)")
    tx_dbm: float = Field(20.0, ge=-30, le=60, description="GCS transmit power, EIRP (dBm)")
    path_loss_exp: float = Field(2.5, ge=1.5, le=6, description="log-distance path-loss exponent (2 free space, 3 cluttered)")
    ref_loss_db: float = Field(32.0, ge=0, le=100, description="path loss at 1 m (dB; free space at 915 MHz: 31.7)")
    noise_dbm: float = Field(-110.0, ge=-180, le=0, description="receiver noise floor (dBm)")
    mid_db: float = Field(6.0, ge=-20, le=40, description="SINR of 50 % packet loss (dB)")
    width_db: float = Field(1.5, gt=0, le=20, description="logistic width of loss vs SINR (dB); 1 % loss is 4.6 widths above mid")


class WorldModel(_Strict):
    k: float = Field(1.0, gt=0, le=1, description="jamming model constant k")
    p_tau: float = Field(0.5, gt=0, lt=1, description="loss threshold P_tau")
    comm_range_m: float = Field(20.0, gt=0, le=MAX_RADIUS_M, description="maximum inter-vehicle communication range d (m)")
    link: LinkModel = Field(default_factory=LinkModel, description="the radio link of sinr jammers (unused by paper ones)")


_PAPER_KEYS = ("A", "r_tau_m")
_SINR_KEYS = ("r50_m", "tx_dbm", "shadow_sigma_db", "shadow_corr_m")


class JammerModel(_Strict):
    """One jammer. ``model = "paper"`` (default): P = k A**r, give A or r_tau_m. ``model = "sinr"``:
    loss logistic in SINR (models.world.sinr), give r50_m (its nominal 50 % contour) or tx_dbm."""

    x: float = Field(ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="jammer x, east (m)")
    y: float = Field(ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="jammer y, north (m)")
    model: Literal["paper", "sinr"] = Field("paper", description="paper: P = k*A**r; sinr: loss logistic in SINR")
    A: float | None = Field(None, gt=0, lt=1, description="paper: strength A in P = k*A**r")
    r_tau_m: float | None = Field(None, gt=0, le=MAX_RADIUS_M, description="paper: danger radius (m), instead of A")
    r50_m: float | None = Field(None, gt=0, le=MAX_RADIUS_M, description="sinr: radius of the nominal 50 %-loss contour (m)")
    tx_dbm: float | None = Field(None, ge=-60, le=80, description="sinr: transmit power, EIRP (dBm), instead of r50_m")
    shadow_sigma_db: float | None = Field(None, ge=0, le=12, description="sinr: shadowing standard deviation (dB; default 2)")
    shadow_corr_m: float | None = Field(None, gt=0, le=MAX_RADIUS_M, description="sinr: shadowing correlation distance (m; default 30)")

    @model_validator(mode="after")
    def _one_strength(self) -> "JammerModel":
        mine, other = (_PAPER_KEYS, _SINR_KEYS) if self.model == "paper" else (_SINR_KEYS[:2], _PAPER_KEYS)
        wrong = [k for k in other if getattr(self, k) is not None]
        if wrong:
            raise ValueError(f"{', '.join(wrong)} is not a setting of a {self.model} jammer")
        if sum(getattr(self, k) is not None for k in mine) != 1:
            raise ValueError(f"give exactly one of {' or '.join(mine)} for a {self.model} jammer")
        return self


class PointModel(_Strict):
    x: float = Field(0.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="x, east (m)")
    y: float = Field(0.0, ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="y, north (m)")


AutopilotName = Literal["ardupilot", "px4"]


class SwarmModel(_Strict):
    vehicles: int = Field(6, ge=1, le=250, description="number of vehicles (sysids 1..N)")
    formation: Literal[FORMATIONS] = Field("triangle", description="formation shape")  # type: ignore[valid-type]
    spacing_m: float = Field(10.0, gt=0, le=1000, description="distance between neighbours in formation (m)")
    start: PointModel = Field(default_factory=PointModel, description="formation centre at start (m)")
    speed_mps: float = Field(5.0, gt=0, le=50, description="the vehicles' own default cruise (m/s): the stub boots "
                             "ArduCopter's WPNAV_SPEED / PX4's MPC_XY_CRUISE at it (stock: 10 and 5 m/s); "
                             "DO_CHANGE_SPEED changes it in flight")
    autopilot: AutopilotName | list[AutopilotName] = Field(
        "ardupilot", description="the stub's vehicles behave as ArduCopter or PX4: one for the swarm, or a list, one per vehicle"
    )

    @model_validator(mode="after")
    def _one_autopilot_each(self) -> "SwarmModel":
        if isinstance(self.autopilot, list) and len(self.autopilot) != self.vehicles:
            raise ValueError(f"autopilot lists {len(self.autopilot)} vehicles, the swarm has {self.vehicles}")
        return self

    def autopilot_of(self, index: int) -> str:
        """The autopilot vehicle ``index`` (sysid index + 1) behaves as."""
        return self.autopilot[index] if isinstance(self.autopilot, list) else self.autopilot


class RadioModel(_Strict):
    """How a vehicle measures its own disruption P (reported as NAMED_VALUE_FLOAT JAM_P)."""

    measurement: Literal["window", "lognormal", "exact"] = Field(
        "window", description="window: lost share of the last window_packets; lognormal: true P times exp(N(0, sigma)); exact"
    )
    window_packets: int = Field(100, ge=1, le=100_000, description="packets per measurement window")
    lognormal_sigma: float = Field(0.1, ge=0, le=3, description="sigma of the log-normal noise")
    report_jam_p: bool = Field(True, description="vehicles send NAMED_VALUE_FLOAT JAM_P/JAM_N; false: only what "
                               "ArduPilot/PX4 send (the GCS then measures loss from sequence gaps)")
    radio_status: bool = Field(True, description="each link's SiK-style radio sends RADIO_STATUS (signal and noise "
                               "levels, sitl_stub.link); false: a link with no such radio")


class Scenario(_Strict):
    seed: int = Field(7, ge=0, le=SEED_MAX, description="seed of every random draw in the run")
    duration_s: float = Field(240.0, gt=0, le=86_400.0, description="give up after this much simulated time (s, at most a day)")
    home: HomeModel = Field(default_factory=HomeModel)
    world: WorldModel = Field(default_factory=WorldModel)
    jammers: list[JammerModel] = Field(
        default_factory=lambda: [JammerModel(x=150.0, y=4.0, A=0.966)], description="jammers; the GCS is never told these"
    )
    swarm: SwarmModel = Field(default_factory=SwarmModel)
    target: PointModel = Field(default_factory=lambda: PointModel(x=300.0, y=0.0), description="formation centre at the target (m)")
    radio: RadioModel = Field(default_factory=RadioModel)

    @model_validator(mode="after")
    def _sinr_reachable(self) -> "Scenario":
        link = self.link_budget()
        for i, j in enumerate(self.jammers):
            if j.model == "sinr" and j.r50_m is not None:
                try:
                    tx_for_r50(j.r50_m, (j.x, j.y), link)
                except ValueError as e:
                    raise ValueError(f"jammer {i + 1}: {e}") from None
        return self

    def jammer_list(self) -> list[Jammer]:
        """The ``paper`` jammers as plain values, with A resolved from r_tau_m where given
        (``sinr_jammers`` has the others; ``models.world.field.make_field`` takes both)."""
        out = []
        for j in self.jammers:
            if j.model != "paper":
                continue
            A = j.A if j.A is not None else strength_for_radius(j.r_tau_m, self.world.p_tau, self.world.k)
            out.append(Jammer(j.x, j.y, float(A), self.world.k))
        return out

    def link_budget(self) -> LinkBudget:
        """The sinr world's link (``world.link``) as plain values."""
        return LinkBudget(**self.world.link.model_dump())

    def sinr_jammers(self) -> list[SinrJammer]:
        """The ``sinr`` jammers as plain values, tx_dbm resolved from r50_m where given."""
        link, out = self.link_budget(), []
        for j in self.jammers:
            if j.model != "sinr":
                continue
            tx = j.tx_dbm if j.tx_dbm is not None else tx_for_r50(j.r50_m, (j.x, j.y), link)
            out.append(SinrJammer(j.x, j.y, float(tx),
                                  SHADOW_SIGMA_DB if j.shadow_sigma_db is None else j.shadow_sigma_db,
                                  SHADOW_CORR_M if j.shadow_corr_m is None else j.shadow_corr_m))
        return out


def _format_error(path: str, err: ValidationError) -> str:
    e = err.errors()[0]
    field = ".".join(str(p) for p in e["loc"]) or "(top level)"
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "extra_forbidden":
        msg = "unknown key"
    more = f" (and {err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{path}: {field}: {msg}{more}"


def parse_scenario(data: dict, where: str = "<scenario>") -> Scenario:
    """Validate a scenario document already parsed from TOML/JSON."""
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format_error(where, err)) from None


def read_table(path: str | Path, error: type[Exception]) -> dict[str, Any]:
    """The top-level table of a TOML (or ``.json``) file; ``error`` with one line naming the
    file and the reason when it cannot be read, parsed, or is not a table. Shared by the
    scenario and the GCS config."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise error(f"{p}: cannot read: {e.strerror}") from None
    try:
        data = json.loads(text) if p.suffix.lower() == ".json" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise error(f"{p}: not valid {'JSON' if p.suffix.lower() == '.json' else 'TOML'}: {e}") from None
    if not isinstance(data, dict):
        raise error(f"{p}: top level must be a table/object")
    return data


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file (``.toml``, or ``.json``)."""
    return parse_scenario(read_table(path, ScenarioError), str(Path(path)))


def scenario_schema() -> str:
    """The JSON Schema of the scenario file, for ``--print-schema``."""
    return json.dumps(Scenario.model_json_schema(), indent=2)
