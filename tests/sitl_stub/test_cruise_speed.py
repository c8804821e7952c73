"""How fast the stub's vehicles fly, measured from their own telemetry over real UDP: the cruise
parameter (WPNAV_SPEED / MPC_XY_CRUISE) unless MAV_CMD_DO_CHANGE_SPEED says otherwise, as a
command or as a mission item, kept as ArduCopter and PX4 keep it (sitl_stub/cruise.py)."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from gcs.protocol.mission import MissionItem, MissionUpload, UploadCompleted, renumber
from tests.sitl_stub.helpers import M, Client, home_of, mission_through, scenario, stub_running, take_off

SPEED = 10.0  # simulated seconds per wall second


def _ground_speed(c: Client, sim_s: float = 3.0) -> tuple[float, float]:
    """Median ground speed (m/s) over ``sim_s`` simulated seconds: from GLOBAL_POSITION_INT's
    vx/vy and from VFR_HUD.groundspeed."""
    msgs = c.collect(sim_s / SPEED)
    gpi = [math.hypot(m.vx, m.vy) / 100.0 for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    hud = [m.groundspeed for m in msgs if m.get_type() == "VFR_HUD"]
    assert len(gpi) > 10 and hud, "no telemetry"
    return float(np.median(gpi)), float(np.median(hud))


def _fly_long_leg(c: Client, sc, extra: list[MissionItem] = ()) -> None:  # type: ignore[no-untyped-def]
    """Take off, upload a 600 m leg east (with ``extra`` items before it) and start it in AUTO."""
    items = mission_through(home_of(sc), [(300.0, 0.0), (600.0, 0.0)], alt_m=10.0)
    items = renumber([items[0], *extra, *items[1:]])
    assert any(isinstance(e, UploadCompleted) for e in c.transfer(MissionUpload(1, 1, items)))
    take_off(c, 1, alt_m=10.0)
    assert c.wait("GLOBAL_POSITION_INT", 5.0, cond=lambda m: m.relative_alt > 9_000) is not None
    ack = c.command(1, M.MAV_CMD_MISSION_START, 0, 0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    c.collect(3.0 / SPEED)  # up to cruise (2.5 m/s/s)


def _param(c: Client, name: str) -> float:
    c.mav.param_request_read_send(1, 1, name.encode(), -1)
    m = c.wait("PARAM_VALUE", 2.0, cond=lambda m: m.param_id.rstrip("\x00") == name)
    assert m is not None, name
    return float(m.param_value)


def _change_speed(c: Client, speed: float, kind: float = 1.0) -> int:
    ack = c.command(1, M.MAV_CMD_DO_CHANGE_SPEED, kind, speed, -1, 0, 0, 0, 0, tries=8, timeout=0.5)
    assert ack is not None
    return int(ack.result)


def test_arducopter_flies_wpnav_speed_and_5_mps_when_commanded_until_the_mode_changes() -> None:
    sc = scenario(swarm={"vehicles": 1, "speed_mps": 10.0}, jammers=[], radio={"report_jam_p": False})
    with stub_running(sc, speed=SPEED) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect() is not None
            assert _param(c, "WPNAV_SPEED") == 1000.0  # cm/s: the scenario's 10 m/s
            assert _change_speed(c, 5.0) == M.MAV_RESULT_FAILED  # on the ground in STABILIZE: no navigating mode
            _fly_long_leg(c, sc)
            gpi, hud = _ground_speed(c)
            assert gpi == pytest.approx(10.0, abs=0.15) and hud == pytest.approx(10.0, abs=0.15)
            assert _change_speed(c, 5.0) == M.MAV_RESULT_ACCEPTED
            c.collect(3.0 / SPEED)
            gpi, hud = _ground_speed(c)
            assert gpi == pytest.approx(5.0, abs=0.1) and hud == pytest.approx(5.0, abs=0.1)
            assert _change_speed(c, 0.0) == M.MAV_RESULT_DENIED and _change_speed(c, 4.0, kind=7) == M.MAV_RESULT_DENIED
            # past the first waypoint (x = 300) the mission goes on at 5 m/s
            assert c.wait("MISSION_ITEM_REACHED", 60.0 / SPEED, cond=lambda m: m.seq == 1) is not None
            c.collect(2.0 / SPEED)
            assert _ground_speed(c)[0] == pytest.approx(5.0, abs=0.1)
            # a mode change starts again from WPNAV_SPEED (ModeAuto::init), as does a new WPNAV_SPEED
            for mode in (5, 3):  # LOITER, then AUTO again
                ack = c.command(1, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, tries=8, timeout=0.5)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            c.collect(5.0 / SPEED)
            assert _ground_speed(c)[0] == pytest.approx(10.0, abs=0.15)
            c.mav.param_set_send(1, 1, b"WPNAV_SPEED", 700.0, M.MAV_PARAM_TYPE_REAL32)
            assert c.wait("PARAM_VALUE", 2.0, cond=lambda m: m.param_id.rstrip("\x00") == "WPNAV_SPEED").param_value == 700.0
            c.collect(3.0 / SPEED)
            assert _ground_speed(c)[0] == pytest.approx(7.0, abs=0.15)
        finally:
            c.close()


def test_a_do_change_speed_mission_item_sets_the_speed_of_the_mission() -> None:
    sc = scenario(swarm={"vehicles": 1, "speed_mps": 10.0}, jammers=[])
    speed_item = MissionItem(seq=0, frame=M.MAV_FRAME_MISSION, command=M.MAV_CMD_DO_CHANGE_SPEED, current=0,
                             autocontinue=1, param1=1.0, param2=5.0, param3=-1.0, param4=0.0, x=0, y=0, z=math.nan)
    with stub_running(sc, speed=SPEED) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect() is not None
            _fly_long_leg(c, sc, [speed_item])  # a NaN z, as MAVSDK sends a DO item: accepted
            assert _ground_speed(c)[0] == pytest.approx(5.0, abs=0.1)
        finally:
            c.close()


def test_px4_cruises_at_mpc_xy_cruise_and_keeps_a_commanded_speed_across_modes() -> None:
    sc = scenario(swarm={"vehicles": 1, "speed_mps": 8.0, "autopilot": "px4"}, jammers=[])
    with stub_running(sc, speed=SPEED) as stub:
        c = Client(stub.ports[0])
        try:
            assert c.connect() is not None
            assert _param(c, "MPC_XY_CRUISE") == 8.0
            assert _change_speed(c, 5.0) == M.MAV_RESULT_ACCEPTED  # PX4 accepts it in any mode, kept
            items = mission_through(home_of(sc), [(300.0, 0.0), (600.0, 0.0)], alt_m=10.0)[1:]
            assert any(isinstance(e, UploadCompleted) for e in c.transfer(MissionUpload(1, 1, renumber(items))))
            ack = c.command(1, M.MAV_CMD_MISSION_START, 0, 0, tries=8, timeout=0.5)  # PX4: arms and flies
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            end = time.monotonic() + 30.0 / SPEED
            while time.monotonic() < end and stub.truth()["vehicles"]["1"]["alt_m"] < 9.0:
                c.collect(0.1)
            c.collect(4.0 / SPEED)
            assert _ground_speed(c)[0] == pytest.approx(5.0, abs=0.1)
            assert _change_speed(c, -1.0) == M.MAV_RESULT_ACCEPTED  # no speed: back to MPC_XY_CRUISE
            c.collect(3.0 / SPEED)
            assert _ground_speed(c)[0] == pytest.approx(8.0, abs=0.15)
            # DO_REPOSITION (into Hold) flies at its param 1, and one without a speed at MPC_XY_CRUISE
            lat, lon = home_of(sc).to_global(300.0, 400.0)
            for speed, flown in ((3.0, 3.0), (-1.0, 8.0)):
                ack = c.command(1, M.MAV_CMD_DO_REPOSITION, speed, 1, 0, math.nan, lat, lon, 10.0, tries=8, timeout=0.5)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
                c.collect(3.0 / SPEED)
                assert _ground_speed(c)[0] == pytest.approx(flown, abs=0.15)
        finally:
            c.close()
