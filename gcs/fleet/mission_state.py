"""What the uploader knows of each vehicle's mission, and the steps of its job chain.

``MissionState`` is one vehicle's mission as ``gcs.fleet.uploader.Uploader`` tracks it
(which version is wanted, on board, being flown; its plan; its upload and command
retries); a ``Job`` is one step of the chain (an upload, a mode command, a start or
set-current command, a reposition) with the machine that runs it. The retry pauses are
here too: a failed upload is tried again after ``upload_backoff_s``, a failed start or
set-current after ``COMMAND_RETRY_S`` (doubling), ``COMMAND_TRIES`` times.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gcs.fleet.events import ModeSet
from gcs.fleet.modes import MISSION_RETRY
from gcs.fleet.plan import MissionPlan
from gcs.protocol.command import CommandAccepted
from gcs.protocol.mission import MissionItem, MissionSetCurrent, SetCurrentCompleted, UploadCompleted

# Back-off before the loop retries a failed upload (s, wall), doubling up to the max.
RETRY_BACKOFF_S = 0.5
RETRY_BACKOFF_MAX_S = 4.0
# A start/set-current command that failed is tried again after this pause (s, wall),
# doubling, at most COMMAND_TRIES times in all; then the chain is given up (``UploadGaveUp``).
# The AUTO steps are mode commands: the mode keeper tries them (gcs.fleet.modes.MISSION_RETRY,
# the same three tries and pauses).
COMMAND_RETRY_S = 0.5
COMMAND_TRIES = MISSION_RETRY.attempts


def upload_backoff_s(attempts: int) -> float:
    """Wall seconds before a failed upload is tried again, after ``attempts`` transfers."""
    return min(RETRY_BACKOFF_S * 2 ** (attempts - 1), RETRY_BACKOFF_MAX_S)


@dataclass
class MissionState:
    """What the uploader knows of one vehicle's mission."""

    wanted_version: int = 0
    wanted_items: list[MissionItem] = field(default_factory=list)
    plan: MissionPlan | None = None  # what the wanted mission was made from (None: read back)
    urgent: bool = False  # repositioned to the plan's waypoints while it uploads
    in_flight: bool = False  # replacing a mission the vehicle is already flying
    onboard_version: int = 0  # last version the vehicle accepted
    active_version: int = 0  # last version the vehicle was told to fly (AUTO/start or set-current done)
    attempts: int = 0
    retry_at: float | None = None
    failures: int = 0
    needs_auto: bool = False  # repositioned (GUIDED): the new mission must be resumed in AUTO
    guided_index: int = -1  # the waypoint it was last sent to by reposition (-1: none)
    command_tries: int = 0  # failed tries of the current chain's start/set-current step
    command_retry: tuple[float, Any] | None = None  # (wall s, job) of a command step to try again
    decided_at: float | None = None  # wall s of the control tick that decided the wanted mission


@dataclass
class Job:
    """One step of a vehicle's chain and the machine that runs it (for one mission version)."""

    kind: str  # "upload" | "mode" | "command" | "set_current" | "reposition"
    machine: Any
    version: int


def succeeded(ev: Any) -> bool:
    """Did a job end well (its transfer completed, its command accepted, its mode set)?"""
    return isinstance(ev, (UploadCompleted, SetCurrentCompleted, CommandAccepted, ModeSet))


def fresh(machine: Any) -> Any:
    """A new copy of a finished command/set-current machine, to run again."""
    if isinstance(machine, MissionSetCurrent):
        return MissionSetCurrent(machine.target[0], machine.target[1], machine.seq, *machine.own)
    return machine.clone() if hasattr(machine, "clone") else machine
