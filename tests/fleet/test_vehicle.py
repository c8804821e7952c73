"""Per-vehicle state and the swarm: frames, P and dP/dt, link loss, sysids across links."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.fleet.swarm import Swarm
from models.world.geo import Home
from models.world.measurement import rate_from_history
from tests.fleet.helpers import M, Radio, heartbeat, named, position, version

HOME = Home(36.3725, 127.3604, 30.0)


def _latlon(x: float, y: float) -> tuple[float, float]:
    return HOME.to_global(x, y)


def _feed(swarm: Swarm, radio: Radio, msg, link: str = "a", wall: float = 0.0):
    return swarm.handle(radio.frame(msg), link, wall)


def test_position_and_velocity_in_the_local_frame() -> None:
    sw, r = Swarm(HOME), Radio(3)
    _feed(sw, r, heartbeat(4, armed=True))
    lat, lon = _latlon(120.0, -40.0)
    v = _feed(sw, r, position(12.5, lat, lon, 30.0, vn=-1.5, ve=4.0))
    assert v is not None and v.sysid == 3 and v.armed and v.mode == "GUIDED"
    assert v.fix.x == pytest.approx(120.0, abs=0.05) and v.fix.y == pytest.approx(-40.0, abs=0.05)
    # MAVLink's vx is north and vy east; the local frame is x east, y north.
    assert (v.fix.vx, v.fix.vy) == pytest.approx((4.0, -1.5))
    assert sw.t_s == pytest.approx(12.5)


def test_reported_p_and_its_rate_over_one_second() -> None:
    sw, r = Swarm(HOME), Radio(1)
    _feed(sw, r, heartbeat())
    for t, p in [(10.0, 0.10), (10.5, 0.12), (11.0, 0.16)]:
        v = _feed(sw, r, named(t, "JAM_P", p))
    _feed(sw, r, named(11.0, "JAM_N", 100))
    assert v.p == pytest.approx(0.16) and v.p_source == "reported" and v.window_packets == 100
    assert v.dpdt == pytest.approx(float(rate_from_history(0.16, 0.10, 1.0)), rel=1e-6)


def test_the_snapshot_says_when_each_p_was_measured() -> None:
    """A tick between two JAM_P reports carries the last P again, with its time: the tracker counts
    it once (``Snapshot.p_t``). A P from link loss slides with every frame: no time (NaN)."""
    sw, a, b = Swarm(HOME), Radio(1), Radio(2)
    lat, lon = _latlon(10.0, 0.0)
    for r in (a, b):
        _feed(sw, r, heartbeat())
    _feed(sw, a, named(10.0, "JAM_P", 0.10))
    for t in (10.1, 10.3):
        for r in (a, b):
            _feed(sw, r, position(t, lat, lon))
        snap = sw.snapshot()
        assert snap.p_t[0] == pytest.approx(10.0) and math.isnan(snap.p_t[1])  # the same measurement, twice
    _feed(sw, a, named(10.5, "JAM_P", 0.12))
    assert sw.snapshot().p_t[0] == pytest.approx(10.5)


def test_p_falls_back_to_sequence_loss_without_jam_p() -> None:
    sw, r = Swarm(HOME), Radio(2)
    _feed(sw, r, heartbeat())
    lat, lon = _latlon(0, 0)
    for i in range(120):
        if i % 4 == 3:
            r.skip()  # one frame lost before every fourth delivered: 1 in 5 lost
        v = _feed(sw, r, position(i * 0.1, lat, lon))
    assert v.p_source == "link-loss"
    assert v.p == pytest.approx(0.2, abs=0.02) and v.link_loss == pytest.approx(0.2, abs=0.02)


def test_one_link_carries_several_vehicles_and_ignores_ground_stations() -> None:
    sw = Swarm(HOME)
    for sysid in (1, 2, 7):
        _feed(sw, Radio(sysid), heartbeat(), link="router")
    gcs = Radio(255, 190)
    _feed(sw, gcs, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), link="router")
    camera = Radio(1, 100)
    _feed(sw, camera, heartbeat(), link="router")
    assert sorted(sw.vehicles) == [1, 2, 7]
    assert sw.vehicles[1].comp_id == 1


def test_one_vehicle_on_two_links_is_one_vehicle() -> None:
    sw = Swarm(HOME)
    r = Radio(4)
    lat, lon = _latlon(50, 5)
    for i in range(5):
        for link in ("radio-a", "radio-b"):
            _feed(sw, r, heartbeat(), link=link, wall=i * 0.1)
            _feed(sw, r, position(i * 0.1, lat, lon), link=link, wall=i * 0.1)
    assert list(sw.vehicles) == [4]
    v = sw.vehicles[4]
    assert v.conflict is None and set(v.sources) == {"radio-a", "radio-b"}
    assert [x.sysid for x in sw.live()] == [4]


def test_two_vehicles_claiming_one_sysid_far_apart_are_reported_not_merged() -> None:
    sw = Swarm(HOME)
    a, b = Radio(5), Radio(5)
    for i in range(3):
        w = 1.0 + i * 0.1
        _feed(sw, a, heartbeat(), "link-a", w)
        _feed(sw, a, position(20 + i * 0.1, *_latlon(0, 0)), "link-a", w)
        _feed(sw, b, heartbeat(), "link-b", w)
        _feed(sw, b, position(20 + i * 0.1, *_latlon(400, 0)), "link-b", w)
    v = sw.vehicles[5]
    assert v.conflict is not None and "link-a" in v.conflict and "link-b" in v.conflict
    assert v.fix.x == pytest.approx(0.0, abs=0.1)  # the second one's telemetry never overwrote the first
    assert sw.live() == [] and sw.alerts() == [v.conflict]


def test_two_autopilot_uids_for_one_sysid_are_a_conflict() -> None:
    sw = Swarm(HOME)
    a, b = Radio(6), Radio(6)
    _feed(sw, a, heartbeat(), "link-a")
    _feed(sw, a, version(0xA1), "link-a")
    _feed(sw, b, heartbeat(), "link-b")
    assert sw.vehicles[6].conflict is None
    _feed(sw, b, version(0xB2), "link-b")
    assert "uids" in sw.vehicles[6].conflict


def test_snapshot_has_live_vehicles_in_sysid_order() -> None:
    sw = Swarm(HOME, comm_range_m=20.0)
    for sysid, (x, y) in [(3, (10.0, 0.0)), (1, (0.0, 0.0)), (2, (5.0, 5.0))]:
        r = Radio(sysid)
        _feed(sw, r, heartbeat())
        _feed(sw, r, position(5.0, *_latlon(x, y), ve=5.0))
        _feed(sw, r, named(5.0, "JAM_P", 0.01 * sysid))
    sw.vehicles[2].lost = True
    snap = sw.snapshot()
    assert snap.n == 2
    assert np.allclose(snap.positions, [[0, 0], [10, 0]], atol=0.05)
    assert np.allclose(snap.p, [0.01, 0.03]) and np.allclose(snap.velocities[:, 0], 5.0)
    assert snap.t == pytest.approx(5.0) and math.isclose(snap.comm_range_m, 20.0)


# ---- issue 13: one frame must not take a vehicle away ------------------------------------

def _fly(sw: Swarm, r: Radio, t0: float, n: int, link: str = "link-a", wall0: float = 1.0) -> None:
    for i in range(n):
        _feed(sw, r, heartbeat(), link, wall0 + i * 0.1)
        _feed(sw, r, position(t0 + i * 0.1, *_latlon(0, 0)), link, wall0 + i * 0.1)


def test_one_position_from_another_boot_on_a_second_link_is_no_conflict() -> None:
    sw, a, b = Swarm(HOME), Radio(5), Radio(5)
    _fly(sw, a, 20.0, 3)
    _feed(sw, b, position(900.0, *_latlon(0, 0)), "link-b", 1.25)  # one frame, another boot time
    _fly(sw, a, 20.3, 3, wall0=1.3)
    v = sw.vehicles[5]
    assert v.conflict is None and [x.sysid for x in sw.live()] == [5]


def test_a_conflict_needs_repeated_evidence_and_expires_with_an_alert() -> None:
    from gcs.fleet.vehicle import CONFLICT_EVIDENCE, CONFLICT_EXPIRE_S
    sw, a, b = Swarm(HOME), Radio(5), Radio(5)
    _fly(sw, a, 20.0, 2)
    for i in range(CONFLICT_EVIDENCE):
        assert sw.vehicles[5].conflict is None
        _feed(sw, b, position(900.0 + i * 0.1, *_latlon(0, 0)), "link-b", 1.15 + i * 0.01)
    v = sw.vehicles[5]
    assert v.conflict is not None and sw.live() == []
    wall = 1.2
    while wall < 1.2 + CONFLICT_EXPIRE_S + 1.0:  # the rival falls silent; the vehicle flies on
        _fly(sw, a, 20.0 + wall, 1, wall0=wall)
        v.failover(wall, 1.0)
        wall += 0.5
    assert v.conflict is None and [x.sysid for x in sw.live()] == [5]
    assert any("conflict over" in x for x in v.alerts), v.alerts
    assert "link-b" not in v.sources


def test_a_rival_that_keeps_disagreeing_keeps_the_conflict() -> None:
    from gcs.fleet.vehicle import CONFLICT_EXPIRE_S
    sw, a, b = Swarm(HOME), Radio(5), Radio(5)
    wall = 1.0
    while wall < 1.0 + 2 * CONFLICT_EXPIRE_S:
        _fly(sw, a, 20.0 + wall, 1, wall0=wall)
        _feed(sw, b, position(20.0 + wall, *_latlon(400, 0)), "link-b", wall + 0.01)
        sw.vehicles[5].failover(wall, 1.0)
        wall += 0.5
    assert sw.vehicles[5].conflict is not None


def test_one_far_future_boot_time_fakes_no_reboot_and_no_clock_jump() -> None:
    sw, r = Swarm(HOME), Radio(2)
    _feed(sw, r, heartbeat())
    v = None
    for i in range(5):
        v = _feed(sw, r, position(10.0 + i * 0.1, *_latlon(0, 0)))
    v = _feed(sw, r, M.MAVLink_global_position_int_message(4_000_000_000, *[int(q * 1e7) for q in _latlon(0, 0)],
                                                           30000, 30000, 0, 0, 0, 0))
    assert v.t_s == pytest.approx(10.4) and sw.t_s == pytest.approx(10.4)
    for i in range(5):
        v = _feed(sw, r, position(10.5 + i * 0.1, *_latlon(0, 0)))
    assert v.reboots == 0 and v.t_s == pytest.approx(10.9) and v.fix.t_s == pytest.approx(10.9)


def test_a_confirmed_forward_jump_is_taken() -> None:
    sw, r = Swarm(HOME), Radio(2)
    _feed(sw, r, heartbeat())
    _feed(sw, r, position(10.0, *_latlon(0, 0)))
    _feed(sw, r, position(200.0, *_latlon(0, 0)))  # a long gap in what was heard
    v = _feed(sw, r, position(200.1, *_latlon(0, 0)))
    assert v.t_s == pytest.approx(200.1) and v.reboots == 0


def test_another_ground_station_with_our_identity_is_alerted() -> None:
    """Issue 13, suspected: 255/190 is QGroundControl's identity as well as ours; a second
    GCS on the links went unnoticed (confirmed: nothing reported it). Now it is alerted."""
    sw = Swarm(HOME, own=(255, 190))
    qgc = Radio(255, 190)
    other = Radio(250, 190)
    for r in (qgc, qgc, other):
        _feed(sw, r, M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), link="radio")
    alerts = sw.alerts()
    assert len(alerts) == 2 and sw.vehicles == {}
    assert "sysid 255, component 190" in alerts[0] and "own identity" in alerts[0]
    assert "sysid 250" in alerts[1] and "own identity" not in alerts[1]
