"""The scenario file (DESIGN: "Scenario file"): a pydantic model with the paper's values as defaults.

TOML or JSON. Unknown keys are errors. Coordinates are metres in the local frame
(x east, y north) around ``home``. ``load_scenario`` turns every problem into one
``ScenarioError`` line naming the file, the field and the reason.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from models.world.formation import FORMATIONS
from models.world.jamming import Jammer, strength_for_radius


class ScenarioError(ValueError):
    """A scenario file that cannot be used; the message is one line naming where and why."""


# Physical bounds (issue 13 item 14): every number is finite (allow_inf_nan=False) and
# inside what the local flat-earth frame and the simulation can carry.
LOCAL_LIMIT_M = 100_000.0  # the local frame's reach from home (m): flat-earth error ~0.1 %
MAX_LAT_DEG = 85.0  # the local frame breaks down at the poles (metres per degree of longitude -> 0)
MAX_FLIGHT_ALT_M = 500.0  # above home
MAX_RADIUS_M = 10_000.0  # a danger radius or radio range
SEED_MAX = 2**32 - 1  # numpy's SeedSequence takes non-negative integers


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class HomeModel(_Strict):
    lat: float = Field(36.3725, ge=-MAX_LAT_DEG, le=MAX_LAT_DEG, description="home latitude (deg)")
    lon: float = Field(127.3604, ge=-180, le=180, description="home longitude (deg)")
    alt_m: float = Field(30.0, ge=2.0, le=MAX_FLIGHT_ALT_M, description="flight altitude above home (m)")


class WorldModel(_Strict):
    k: float = Field(1.0, gt=0, le=1, description="jamming model constant k")
    p_tau: float = Field(0.5, gt=0, lt=1, description="loss threshold P_tau")
    comm_range_m: float = Field(20.0, gt=0, le=MAX_RADIUS_M, description="maximum inter-vehicle communication range d (m)")


class JammerModel(_Strict):
    x: float = Field(ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="jammer x, east (m)")
    y: float = Field(ge=-LOCAL_LIMIT_M, le=LOCAL_LIMIT_M, description="jammer y, north (m)")
    A: float | None = Field(None, gt=0, lt=1, description="strength A in P = k*A**r")
    r_tau_m: float | None = Field(None, gt=0, le=MAX_RADIUS_M, description="danger radius (m), instead of A")

    @model_validator(mode="after")
    def _one_strength(self) -> "JammerModel":
        if (self.A is None) == (self.r_tau_m is None):
            raise ValueError("give exactly one of A or r_tau_m")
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
    speed_mps: float = Field(5.0, gt=0, le=50, description="cruise speed (m/s)")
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

    def jammer_list(self) -> list[Jammer]:
        """The jammers as plain values, with A resolved from r_tau_m where given."""
        out = []
        for j in self.jammers:
            A = j.A if j.A is not None else strength_for_radius(j.r_tau_m, self.world.p_tau, self.world.k)
            out.append(Jammer(j.x, j.y, float(A), self.world.k))
        return out


def _format_error(path: str, err: ValidationError) -> str:
    e = err.errors()[0]
    field = ".".join(str(p) for p in e["loc"]) or "(top level)"
    msg = e["msg"]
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
