"""Heartbeat supervision on a fake clock: found, lost, found again."""
from __future__ import annotations

import pytest

from gcs.protocol.heartbeat import HeartbeatSupervisor, VehicleFound, VehicleLost
from gcs.protocol.mission_types import DIALECT
from tests.protocol.helpers import stamp

m = DIALECT


def hb(sysid: int, mav_type: int = m.MAV_TYPE_QUADROTOR):
    return stamp(m.MAVLink_heartbeat_message(mav_type, m.MAV_AUTOPILOT_PX4, 0, 0, 4, 3), sysid, 1)


def test_found_lost_found_again() -> None:
    sup = HeartbeatSupervisor(timeout_s=3.0)
    for t in (0.0, 1.0, 2.0):
        sup.handle_message(hb(1), t)
    assert sup.poll_events() == [VehicleFound(1, 0.0)]
    assert sup.next_timer() == pytest.approx(5.0)
    assert sup.handle_timer(4.9) == [] and sup.poll_events() == []
    sup.handle_timer(5.0)
    assert sup.poll_events() == [VehicleLost(1, pytest.approx(3.0))]
    assert not sup.alive(1) and sup.next_timer() is None
    sup.handle_message(hb(1), 9.0)
    assert sup.poll_events() == [VehicleFound(1, 9.0)] and sup.alive(1)


def test_each_vehicle_on_its_own_and_ground_stations_ignored() -> None:
    sup = HeartbeatSupervisor(timeout_s=2.0, own_system=255)
    sup.handle_message(hb(1), 0.0)
    sup.handle_message(hb(2), 1.0)
    sup.handle_message(hb(200, m.MAV_TYPE_GCS), 1.0)
    sup.handle_message(hb(255), 1.0)
    sup.poll_events()
    assert sup.sysids == [1, 2]
    sup.handle_message(hb(2), 2.5)
    sup.handle_timer(sup.next_timer() or 0.0)
    assert sup.poll_events() == [VehicleLost(1, pytest.approx(2.0))]
    assert sup.alive(2) and sup.last_heard(2) == 2.5
    assert sup.last_heartbeat(2).autopilot == m.MAV_AUTOPILOT_PX4


def test_other_messages_count_only_when_asked() -> None:
    pos = stamp(m.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0), 1, 1)
    strict, lenient = HeartbeatSupervisor(timeout_s=2.0), HeartbeatSupervisor(timeout_s=2.0, any_message=True)
    for sup in (strict, lenient):
        sup.handle_message(pos, 0.0)  # a position alone does not introduce a vehicle
        sup.handle_message(hb(1), 0.0)
        sup.handle_message(pos, 1.5)
    assert strict.next_timer() == pytest.approx(2.0)
    assert lenient.next_timer() == pytest.approx(3.5)
