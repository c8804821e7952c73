"""The stub's mission server: the shared protocol, plus the item checks an autopilot makes.

Each vehicle keeps the mission protocol rules of one autopilot (``AUTOPILOTS``; ArduPilot
by default, PX4 with ``antijam sitl --autopilot px4``): ``mission_server`` builds it.

ArduPilot refuses a mission item whose location cannot be flown (``AP_Mission``'s
``check_lat``/``check_lng``: ``MAV_MISSION_INVALID_PARAM5_X`` / ``PARAM6_Y``) and one with
a non-finite altitude (``MAV_MISSION_INVALID_PARAM7``). A refused item cancels the
upload and the accepted mission stays as it was (the shared ``MissionServer`` rule).
"""
from __future__ import annotations

import math

from gcs.protocol.mission import DIALECT as M
from gcs.protocol.mission import MissionItem, MissionServer
from gcs.protocol.mission_server_px4 import Px4MissionServer
from gcs.protocol.mission_types import GLOBAL_FRAMES
from sitl_stub.command_server import ALT_MAX_M

LAT_MAX_E7, LON_MAX_E7 = 90 * 10**7, 180 * 10**7


class CheckedMissionServer(MissionServer):
    """``MissionServer`` that also refuses items a vehicle cannot fly; counts them in ``refused_items``."""

    refused_items = 0

    def _refusal(self, item: MissionItem) -> int | None:  # type: ignore[override]
        refusal = MissionServer._refusal(item)
        if refusal is None:
            refusal = location_refusal(item)
        if refusal is not None:
            self.refused_items += 1
        return refusal


class CheckedPx4MissionServer(Px4MissionServer, CheckedMissionServer):
    """PX4's rules (``Px4MissionServer``) with the same item checks."""


AUTOPILOTS = {"ardupilot": CheckedMissionServer, "px4": CheckedPx4MissionServer}


def mission_server(system_id: int, component_id: int, autopilot: str = "ardupilot") -> MissionServer:
    """The mission server of one vehicle with ``autopilot``'s rules (a key of ``AUTOPILOTS``)."""
    try:
        return AUTOPILOTS[autopilot](system_id, component_id)
    except KeyError:
        raise ValueError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}") from None


NAV_COMMANDS_END = 100  # MAV_CMD 16..95 are NAV commands with a location; DO/CONDITION items carry none


def location_refusal(item: MissionItem) -> int | None:
    """The MAV_MISSION_RESULT refusing ``item``'s position, or None when it can be flown
    (a DO item such as DO_CHANGE_SPEED has no position: MAVSDK sends its x, y, z as 0/NaN)."""
    if item.command >= NAV_COMMANDS_END:
        return None
    if item.frame in GLOBAL_FRAMES:
        if abs(item.x) > LAT_MAX_E7:
            return M.MAV_MISSION_INVALID_PARAM5_X
        if abs(item.y) > LON_MAX_E7:
            return M.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(item.z) or abs(item.z) > ALT_MAX_M:
        return M.MAV_MISSION_INVALID_PARAM7
    return None
