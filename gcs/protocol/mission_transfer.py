"""What a GCS-side mission transfer is told (timeouts) and tells (events).

Rules for this module: plain frozen values only; the machines are in ``mission_client``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.protocol.mission_server import REREQUEST_S, UPLOAD_CANCEL_S
from gcs.protocol.mission_types import MissionItem

# mavlink.io mission protocol ("Timeouts and retries"): a message that expects an answer
# is resent when its timeout expires; 1500 ms by default, 250 ms for mission items,
# about 5 retries. from_link() stays inside 250-1500 ms.
ITEM_TIMEOUT_MIN_S = 0.25
ITEM_TIMEOUT_MAX_S = 1.5
DEFAULT_RETRIES = 5
MAX_RETRIES_CAP = 20  # our bound, so a dead link fails within seconds, not minutes
DEFAULT_RESTARTS = 3
MAX_RESTARTS_CAP = 20
# from_link() sizes retries and restarts so that all of them failing is this unlikely.
TARGET_FAILURE_P = 1e-3


def _attempts_for(fail_p: float, floor: int, cap: int) -> int:
    """Tries after the first so that all of them failing (each with ``fail_p``) is
    below ``TARGET_FAILURE_P``, inside [floor, cap]."""
    if fail_p <= 0.0:
        return floor
    if fail_p >= 1.0:
        return cap
    needed = math.ceil(math.log(TARGET_FAILURE_P) / math.log(fail_p)) - 1
    return min(max(needed, floor), cap)


@dataclass(frozen=True)
class TransferTimeouts:
    """How patient a transfer is.

    ``item_timeout_s``: time (s) to wait for the vehicle's answer before resending (the
    COUNT, the item last sent, a request of a download, ...).
    ``max_retries``: resends in a row without progress before the transfer fails (an
    upload waiting on items also waits out ``vehicle_cancel_s``, see below).
    ``vehicle_rerequest_s``: time (s) the vehicle takes to re-request a lost item on its
    own during an upload (ArduPilot: 1 s); informative, the GCS does not wait for it.
    ``vehicle_cancel_s``: time (s) without an item after which the vehicle gives an
    upload up (ArduPilot: 8 s); while items are outstanding the GCS is at least as patient.
    ``max_restarts``: new MISSION_COUNTs an upload may send after the vehicle left it
    (MAV_MISSION_ERROR / OPERATION_CANCELLED, or silence after the last item).
    ``max_duration_s``: hard limit (s) on the whole transfer.
    """

    item_timeout_s: float = ITEM_TIMEOUT_MAX_S
    max_retries: int = DEFAULT_RETRIES
    vehicle_rerequest_s: float = REREQUEST_S
    vehicle_cancel_s: float = UPLOAD_CANCEL_S
    max_restarts: int = DEFAULT_RESTARTS
    max_duration_s: float = 120.0

    @classmethod
    def from_link(cls, rtt_s: float, loss: float) -> TransferTimeouts:
        """Timeouts sized from a measured round-trip time (s) and one-way loss share.

        The item timeout is three round trips plus 50 ms, inside the spec's range; the
        retries make all of them failing less likely than ``TARGET_FAILURE_P`` (a round
        trip fails with 1 - (1 - loss)^2), and so do the restarts (an upload restarts
        when the vehicle's one final ACK is lost, with ``loss``).
        """
        rtt = rtt_s if math.isfinite(rtt_s) and rtt_s >= 0 else ITEM_TIMEOUT_MAX_S
        p = min(max(loss if math.isfinite(loss) else 1.0, 0.0), 1.0)
        timeout = min(max(3.0 * rtt + 0.05, ITEM_TIMEOUT_MIN_S), ITEM_TIMEOUT_MAX_S)
        retries = _attempts_for(1.0 - (1.0 - p) ** 2, DEFAULT_RETRIES, MAX_RETRIES_CAP)
        restarts = _attempts_for(p, DEFAULT_RESTARTS, MAX_RESTARTS_CAP)
        return cls(item_timeout_s=timeout, max_retries=retries, max_restarts=restarts)


# --- events


@dataclass(frozen=True)
class UploadCompleted:
    """The vehicle acknowledged the whole mission with MAV_MISSION_ACCEPTED."""

    retries: int
    elapsed_s: float


@dataclass(frozen=True)
class UploadFailed:
    """The upload ended without acceptance; ``result`` is the vehicle's MAV_MISSION_RESULT
    when it refused, None when the link gave out."""

    reason: str
    result: int | None


@dataclass(frozen=True)
class DownloadCompleted:
    """The vehicle's whole mission was read."""

    items: tuple[MissionItem, ...]
    retries: int = 0
    elapsed_s: float = 0.0


@dataclass(frozen=True)
class DownloadFailed:
    """The download ended without the whole mission."""

    reason: str
    result: int | None


@dataclass(frozen=True)
class ClearCompleted:
    """The vehicle acknowledged MISSION_CLEAR_ALL."""

    retries: int


@dataclass(frozen=True)
class ClearFailed:
    """The vehicle refused MISSION_CLEAR_ALL or never answered."""

    reason: str
    result: int | None


@dataclass(frozen=True)
class SetCurrentCompleted:
    """The vehicle reported the requested item as current (MISSION_CURRENT)."""

    seq: int
    retries: int


@dataclass(frozen=True)
class SetCurrentFailed:
    """The vehicle never reported the requested item as current."""

    reason: str


TransferEvent = (
    UploadCompleted | UploadFailed | DownloadCompleted | DownloadFailed
    | ClearCompleted | ClearFailed | SetCurrentCompleted | SetCurrentFailed
)
