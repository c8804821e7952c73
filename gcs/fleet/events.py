"""What the fleet's machines report: past-tense facts, as dataclasses, through ``poll_events()``.

Every per-vehicle machine (``gcs.fleet.uploader``, ``gcs.fleet.modes``, the station in
``gcs.fleet.station``) hands its news to the service as one of these, so the service and
the tests match on the class (``isinstance``), never on a string or a class name. All
carry the vehicle's ``sysid``; mission events the mission ``version`` they are about.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MissionEvent:
    """Something that happened to one version of one vehicle's mission."""

    sysid: int
    version: int


@dataclass(frozen=True)
class MissionUploaded(MissionEvent):
    """The vehicle accepted the whole mission (MISSION_ACK accepted). ``reaction_s``: wall
    seconds from the control tick that decided the plan to that ACK (None: not from a tick);
    ``retries``: item and count resends of the transfer; ``elapsed_s``: its wall time;
    ``attempt``: transfers of this mission so far (1: the first went through)."""

    reaction_s: float | None = None
    retries: int = 0
    elapsed_s: float = 0.0
    attempt: int = 1


@dataclass(frozen=True)
class UploadAttemptFailed(MissionEvent):
    """One upload failed (``reason``); the uploader tries again after a back-off while it is still wanted."""

    reason: str = ""


@dataclass(frozen=True)
class MissionStarted(MissionEvent):
    """The vehicle was told to fly the mission (AUTO/start or set-current done)."""


@dataclass(frozen=True)
class UploadGaveUp(MissionEvent):
    """A mode, start or set-current step after the upload failed every try: the chain ends."""


@dataclass(frozen=True)
class Repositioned(MissionEvent):
    """An urgent mission's first DO_REPOSITION was accepted. ``reaction_s``: wall seconds from
    the control tick that decided the plan to that COMMAND_ACK (None: not from a tick)."""

    reaction_s: float | None = None


@dataclass(frozen=True)
class RepositionFailed(MissionEvent):
    """An urgent mission's first DO_REPOSITION went unanswered or was refused (the upload goes on)."""


@dataclass(frozen=True)
class ModeSet:
    """A DO_SET_MODE took: ACKed, or (for the keeper's own) seen in the vehicle's heartbeat."""

    sysid: int
    mode: int
    retries: int = 0  # resends of the last try
    elapsed_s: float = 0.0  # wall s from the last try's first send
    seen: bool = False  # ended by the heartbeat showing the mode, not by the ACK


@dataclass(frozen=True)
class ModeNotSet:
    """A DO_SET_MODE failed every try (DENIED, no answer)."""

    sysid: int
    mode: int
    reason: str
    result: int | None
    attempts: int


@dataclass(frozen=True)
class PlanSent:
    """A mission upload to ``sysid`` began (vehicle time ``t``, waypoints in local metres)."""

    sysid: int
    t: float
    waypoints: tuple[tuple[float, float], ...]
    reason: str


@dataclass(frozen=True)
class SwarmStarted:
    """The first plan went out, or missions read back are flown on (vehicle time ``t``); the slots (m)."""

    t: float
    goals: dict[int, tuple[float, float]]


@dataclass(frozen=True)
class TakeoffFailed:
    """A required take-off step (GUIDED, arm, takeoff) failed every try: the vehicle is not flown."""

    sysid: int
    step: str
    attempts: int
    reason: str


@dataclass(frozen=True)
class MissionReadBack:
    """A restarted GCS read a flying vehicle's mission back (``items`` items, home included)."""

    sysid: int
    items: int


@dataclass(frozen=True)
class ReadBackFailed:
    """Reading a flying vehicle's mission back failed (it is planned from scratch)."""

    sysid: int
    reason: str


@dataclass(frozen=True)
class SpeedSet:
    """A DO_CHANGE_SPEED to ``speed_mps`` was accepted (``why``: what made it: a mode entered,
    a caution, a vehicle measured too fast); ``measured_mps``: its measured cruise then (None: none yet)."""

    sysid: int
    speed_mps: float
    why: str
    measured_mps: float | None = None
    retries: int = 0
    elapsed_s: float = 0.0


@dataclass(frozen=True)
class SpeedNotSet:
    """A DO_CHANGE_SPEED went unanswered or was refused (``result``: the MAV_RESULT, None: no answer)."""

    sysid: int
    speed_mps: float
    reason: str
    result: int | None


@dataclass(frozen=True)
class SpeedTooFast:
    """A vehicle was measured faster than it was told by more than ``gcs.fleet.speed.FAST_SHARE``."""

    sysid: int
    measured_mps: float
    told_mps: float
