"""What a GCS-side mission transfer is told (timeouts) and tells (events).

Rules for this module: plain frozen values only; the machines are in ``mission_client``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.protocol.mission_server import REREQUEST_S
from gcs.protocol.mission_types import MissionItem

# mavlink.io mission protocol ("Timeouts and retries"): a GCS waits 1500 ms by default
# for the next message of a transfer and retries about 5 times; 250 ms is the shortest
# per-item timeout worth using on a fast link. from_link() stays inside this range.
ITEM_TIMEOUT_MIN_S = 0.25
ITEM_TIMEOUT_MAX_S = 1.5
DEFAULT_RETRIES = 5
MAX_RETRIES_CAP = 20  # our bound, so a dead link fails within seconds, not minutes
# from_link() sizes retries so that all of them failing is this unlikely.
TARGET_FAILURE_P = 1e-3


@dataclass(frozen=True)
class TransferTimeouts:
    """How patient a transfer is.

    ``item_timeout_s``: time (s) to wait for the vehicle's answer before resending.
    ``max_retries``: resends in a row without progress before the transfer fails.
    ``vehicle_rerequest_s``: time (s) the vehicle takes to re-request a lost item on
    its own during an upload (ArduPilot: 1 s), so the GCS waits that much longer there.
    ``max_duration_s``: hard limit (s) on the whole transfer.
    """

    item_timeout_s: float = ITEM_TIMEOUT_MAX_S
    max_retries: int = DEFAULT_RETRIES
    vehicle_rerequest_s: float = REREQUEST_S
    max_duration_s: float = 120.0

    @classmethod
    def from_link(cls, rtt_s: float, loss: float) -> TransferTimeouts:
        """Timeouts sized from a measured round-trip time (s) and one-way loss share.

        The item timeout is three round trips plus 50 ms, inside the spec's range; the
        retries make all of them failing less likely than ``TARGET_FAILURE_P``.
        """
        rtt = rtt_s if math.isfinite(rtt_s) and rtt_s >= 0 else ITEM_TIMEOUT_MAX_S
        p = min(max(loss if math.isfinite(loss) else 1.0, 0.0), 1.0)
        timeout = min(max(3.0 * rtt + 0.05, ITEM_TIMEOUT_MIN_S), ITEM_TIMEOUT_MAX_S)
        round_trip_fails = 1.0 - (1.0 - p) ** 2
        if round_trip_fails <= 0.0:
            retries = DEFAULT_RETRIES
        elif round_trip_fails >= 1.0:
            retries = MAX_RETRIES_CAP
        else:
            needed = math.ceil(math.log(TARGET_FAILURE_P) / math.log(round_trip_fails)) - 1
            retries = min(max(needed, DEFAULT_RETRIES), MAX_RETRIES_CAP)
        return cls(item_timeout_s=timeout, max_retries=retries)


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
