"""The mission plan (gcs.fleet.plan): items, reposition targets and the read-back path all
derive from one object, and the degree / 1e7-integer conversion is exact both ways."""
from __future__ import annotations

import numpy as np

from gcs.fleet.plan import SLOT_ACCEPT_M, MissionPlan, from_e7, to_e7
from gcs.protocol.mission_types import DIALECT as M
from models.world.geo import Home

HOME = Home(36.3725, 127.3604, 30.0)
PLAN = MissionPlan.of(HOME, 30.0, [(40.0, -12.5), (120.0, -30.0), (290.0, 8.66)], version=3)


def test_items_are_home_then_the_waypoints_with_the_slot_last() -> None:
    items = PLAN.items()
    assert len(items) == 4 and (items[0].lat, items[0].lon) == (round(HOME.lat, 7), round(HOME.lon, 7))
    assert all(it.command == M.MAV_CMD_NAV_WAYPOINT and it.z == 30.0 for it in items[1:])
    assert [it.param2 for it in items[1:]] == [0.0, 0.0, SLOT_ACCEPT_M]  # only the slot has a radius
    assert [it.current for it in items] == [0, 0, 0, 0]
    assert [it.current for it in PLAN.items(in_flight=True)] == [0, 1, 0, 0]  # replacing in flight


def test_reposition_targets_are_the_items_positions() -> None:
    targets = PLAN.targets()
    assert [(x, y) for x, y, _ in targets] == [(it.x, it.y) for it in PLAN.items()[1:]]
    assert all(alt == 30.0 for _, _, alt in targets)


def test_a_plan_read_back_is_the_plan_it_was_made_from() -> None:
    back = MissionPlan.from_items(PLAN.items(in_flight=True), HOME, version=3)
    assert back is not None and back.alt_m == 30.0 and back.version == 3
    assert np.allclose(back.path, PLAN.path, atol=0.02)  # 1e-7 degrees is about a centimetre
    assert back.slot is not None and np.allclose(back.slot, PLAN.waypoints[-1], atol=0.02)


def test_e7_round_trip() -> None:
    lat_e7, lon_e7 = to_e7(36.3725123, 127.3604567)
    assert (lat_e7, lon_e7) == (363725123, 1273604567)
    assert from_e7(lat_e7, lon_e7) == (36.3725123, 127.3604567)
