"""One vehicle's newest mission as one object (``MissionPlan``), and the frames it is told in.

Everything the GCS tells a vehicle about where to fly derives from a plan: the mission
items it uploads (item 0 home, then the waypoints at the flight altitude, the last one
the formation slot with ``SLOT_ACCEPT_M``; ``current=1`` on item 1 when the mission
replaces one flown already, so the vehicle goes on with it at once), the reposition
targets an urgent mission starts with (lat_e7, lon_e7, alt_m: sent as COMMAND_INT, no
float32 rounding), and, the other way round, the path a mission read back from a vehicle
stands for (``MissionPlan.from_items``: a restarted GCS flies on what it finds). Before,
a threatened vehicle's path was kept three times (controller, service, uploader) and
local metres became lat/lon in three files; the conversion between degrees and the
MAVLink integers (degrees * 1e7) is here, once, on top of ``models.world.geo.Home``
(which turns local metres into degrees and back).

The controller keeps its own memory of the paths it planned (``Controller.paths``, the
decision's input); the plan is what was made of a path for the vehicle, and the uploader
holds the newest one per vehicle (``Uploader.plan``).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from gcs.protocol.mission import MissionItem, waypoint
from gcs.protocol.mission_types import DIALECT as M
from gcs.protocol.mission_types import GLOBAL_FRAMES
from models.world.geo import Home

Array = NDArray[np.float64]
# MAVLink integer coordinates: degrees * 1e7 (common.xml, MISSION_ITEM_INT / COMMAND_INT / GLOBAL_POSITION_INT).
E7 = 1e7
# Acceptance radius of the final (formation slot) waypoint (m).
SLOT_ACCEPT_M = 1.0


def to_e7(lat: float, lon: float) -> tuple[int, int]:
    """Degrees as the MAVLink integers (degrees * 1e7, rounded)."""
    return int(round(lat * E7)), int(round(lon * E7))


def from_e7(lat_e7: float, lon_e7: float) -> tuple[float, float]:
    """The MAVLink integers (degrees * 1e7) as degrees."""
    return lat_e7 / E7, lon_e7 / E7


@dataclass(frozen=True)
class MissionPlan:
    """The waypoints of one mission (local metres, the slot last) at one altitude."""

    home: Home
    alt_m: float
    waypoints: tuple[tuple[float, float], ...]
    version: int = 0

    @classmethod
    def of(cls, home: Home, alt_m: float, waypoints: Sequence[Sequence[float]], version: int = 0) -> MissionPlan:
        """A plan from any sequence of (x, y) points (m)."""
        return cls(home, float(alt_m), tuple((float(x), float(y)) for x, y in waypoints), version)

    @property
    def path(self) -> Array:
        """The waypoints as an (M, 2) array (m)."""
        return np.array(self.waypoints, dtype=float).reshape(-1, 2)

    @property
    def slot(self) -> tuple[float, float] | None:
        """Where it ends (m): the vehicle's formation slot, or where a zone cut it short."""
        return self.waypoints[-1] if self.waypoints else None

    def items(self, in_flight: bool = False, first_waypoint: int = 1) -> list[MissionItem]:
        """Item 0 = home, then the waypoints at the flight altitude; the last one is the slot.
        ``in_flight``: it replaces a mission flown already, so item 1 is made current.
        ``first_waypoint`` 0 (PX4, which flies every item from 0: an item 0 at home would be
        flown there first): no home item, the waypoints from item 0, item 0 current."""
        items = [waypoint(0, self.home.lat, self.home.lon, 0.0)] if first_waypoint else []
        n = len(self.waypoints) + first_waypoint - 1
        for i, (x, y) in enumerate(self.waypoints, start=first_waypoint):
            lat, lon = self.home.to_global(x, y)
            items.append(waypoint(i, lat, lon, self.alt_m, accept_radius_m=SLOT_ACCEPT_M if i == n else 0.0))
        if (in_flight or not first_waypoint) and len(items) > first_waypoint:
            k = first_waypoint  # the vehicle goes on with the first waypoint at once
            items[k] = replace(items[k], current=1)
        return items

    def targets(self) -> list[tuple[int, int, float]]:
        """The waypoints as reposition targets: (lat_e7, lon_e7, alt_m)."""
        return [(*to_e7(*self.home.to_global(x, y)), self.alt_m) for x, y in self.waypoints]

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], home: Home, version: int = 0,
                   first_waypoint: int = 1) -> MissionPlan | None:
        """The plan a mission as the GCS uploads it stands for: item 0 is home and skipped
        (``first_waypoint`` 0, PX4's numbering: none is),
        every global NAV_WAYPOINT after it a waypoint, the last one the slot. None when there
        is none, or an item is no waypoint of ours (another GCS's mission, or a waypoint at
        lat/lon 0, 0: an unset position)."""
        pts = []
        for it in items[first_waypoint:]:
            if it.command != M.MAV_CMD_NAV_WAYPOINT or it.frame not in GLOBAL_FRAMES or (it.x == 0 and it.y == 0):
                return None
            x, y = home.to_local(*from_e7(it.x, it.y))
            if not (math.isfinite(x) and math.isfinite(y)):
                return None
            pts.append((x, y))
        if not pts:
            return None
        return cls.of(home, items[-1].z, pts, version)


def items_to_path(items: Sequence[MissionItem], home: Home, first_waypoint: int = 1) -> Array | None:
    """The local-frame path (M, 2) of a mission as the GCS uploads it (``MissionPlan.from_items``)."""
    plan = MissionPlan.from_items(items, home, first_waypoint=first_waypoint)
    return plan.path if plan is not None else None
