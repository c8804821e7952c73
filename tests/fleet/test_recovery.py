"""Restarts, fast: missions read back into paths, adoption, the take-off
decision waiting for the vehicle's state, a restart seen in the boot clock, and one GCS
restarted over real UDP against the stub (it reads the mission back instead of planning)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gcs.control.controller import ControlParams, Controller, VehicleView
from gcs.fleet.takeoff import Flight
from gcs.protocol.mission import MissionItem, waypoint
from gcs.protocol.mission_server import MissionServer
from gcs.fleet.plan import items_to_path
from gcs.fleet.readback import Downloads, adopt
from gcs.fleet.takeover import fresh_path
from gcs.fleet.uploader import Uploader
from gcs.fleet.vehicle import Vehicle
from models.world.geo import Home
from tests.fleet.helpers import M, Radio, heartbeat, position
from tests.reliability.helpers import StubProc, service, small_scenario, step_until, uploaded

HOME = Home(36.3725, 127.3604, 30.0)


def _mission(path: list[tuple[float, float]]) -> list[MissionItem]:
    """As the service uploads one: item 0 = home, then the waypoints at 30 m."""
    items = [waypoint(0, HOME.lat, HOME.lon, 0.0)]
    for i, (x, y) in enumerate(path, start=1):
        items.append(waypoint(i, *HOME.to_global(x, y), 30.0))
    return items


def test_a_mission_read_back_is_the_path_it_was_made_from() -> None:
    path = [(40.0, -12.5), (120.0, -30.0), (290.0, 8.66)]
    got = items_to_path(_mission(path), HOME)
    assert got is not None and got.shape == (3, 2)
    assert np.allclose(got, path, atol=0.02)  # 1e-7 degrees is about a centimetre


def test_a_mission_not_ours_or_empty_gives_no_path() -> None:
    assert items_to_path(_mission([]), HOME) is None  # home only
    land = MissionItem(1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_CMD_NAV_LAND, 0, 1, 0, 0, 0, 0, 0, 0, 0.0)
    assert items_to_path(_mission([(10.0, 0.0)]) + [land], HOME) is None


def test_adopted_missions_become_the_controllers_and_uploaders_own() -> None:
    dl = Downloads()
    dl.results = {1: tuple(_mission([(50.0, 0.0), (100.0, 5.0)])), 2: None, 3: tuple(_mission([]))}
    dl.reasons = {2: "no answer"}
    good, bad = dl.adoptable(HOME)
    assert sorted(good) == [1] and sorted(bad) == [2, 3]
    assert "no answer" in bad[2]
    ctl = Controller(ControlParams(target=(100.0, 0.0)), None)
    up = Uploader()
    adopt(ctl, up, good, {1: 1})
    assert ctl.goals[1] == good[1].goal and math.dist(ctl.goals[1], (100.0, 5.0)) < 0.05
    assert ctl.versions[1] == up.active_version(1) == 1 and not up.busy(1)
    # flying item 2 of the adopted mission: only its last leg is ahead
    v = VehicleView(1, 60.0, 0.0, True, mission_seq=2, mission_version=1)
    rest = ctl.remaining(v)
    assert rest is not None and rest.shape == (1, 2) and math.dist(tuple(rest[0]), (100.0, 5.0)) < 0.05


def test_downloads_collect_completed_and_failed_transfers() -> None:
    dl, srv, gcs, radio = Downloads(), MissionServer(4, 1), Radio(255, 190), Radio(4)
    srv.items = tuple(_mission([(50.0, 0.0), (100.0, 5.0)]))
    out = dl.start(4, 0.0) + dl.start(5, 0.0)
    assert [m.get_type() for _, m in out] == ["MISSION_REQUEST_LIST"] * 2 and dl.pending
    assert dl.start(4, 0.1) == []  # once per vehicle
    while out:  # vehicle 4 answers every request; vehicle 5 never does
        s, msg = out.pop(0)
        if s == 4:
            for reply in srv.handle_message(gcs.frame(msg), 0.2):
                out += dl.handle_message(4, radio.frame(reply), 0.2)
    assert dl.results == {4: srv.items} and dl.pending
    t = 0.2
    while dl.pending and t < 300.0:  # nobody answers vehicle 5: its transfer gives up on its own
        t = dl.next_timer() or t + 1.0
        dl.handle_timer(t)
    assert dl.results[4] == srv.items and dl.results[5] is None and 5 in dl.reasons and 4 not in dl.reasons


def test_a_fresh_path_goes_round_a_zone_in_the_way() -> None:
    from gcs.control.planner import Zone

    params = ControlParams(target=(200.0, 0.0))
    straight = fresh_path((0.0, 0.0), (200.0, 0.0), [], params)
    assert straight.shape == (1, 2)
    around = fresh_path((0.0, 0.0), (200.0, 0.0), [Zone(100.0, 0.0, 30.0)], params)
    assert len(around) > 1 and math.dist(tuple(around[-1]), (200.0, 0.0)) < 1e-6
    assert all(math.dist(tuple(p), (100.0, 0.0)) >= 30.0 for p in around)


def _commands(out: list) -> list[int]:
    return [int(m.command) for _, m in out if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")]


def test_flight_waits_for_the_vehicles_state_before_deciding_airborne() -> None:
    radio = Radio(1)
    fl = Flight(30.0)
    out = fl.add(1, 0.0)
    assert [m.get_type() for _, m in out] == ["REQUEST_DATA_STREAM"] and fl.phase(1) == "waiting"
    # an armed heartbeat without a position says nothing of the altitude: no command yet
    assert _commands(fl.handle_message(1, radio.frame(heartbeat(3, armed=True)), 0.1)) == []
    assert fl.found_airborne(1) is None
    assert [m.get_type() for _, m in fl.handle_timer(1.2)] == ["REQUEST_DATA_STREAM"]  # asked again
    out = fl.handle_message(1, radio.frame(position(40.0, HOME.lat, HOME.lon, 30.0)), 1.3)
    assert fl.found_airborne(1) is True
    cmds = _commands(out)
    assert M.MAV_CMD_COMPONENT_ARM_DISARM not in cmds and M.MAV_CMD_DO_SET_MODE not in cmds
    fl.update(1, 30.0, True)
    assert fl.ready(1)


def test_flight_of_a_disarmed_vehicle_starts_with_guided_and_arm_at_its_heartbeat() -> None:
    radio = Radio(2)
    fl = Flight(30.0)
    fl.add(2, 0.0)
    out = fl.handle_message(2, radio.frame(heartbeat(0, armed=False)), 0.1)
    assert fl.found_airborne(2) is False
    assert _commands(out) == [M.MAV_CMD_DO_SET_MODE]
    fl.reset(2)
    assert fl.phase(2) == "unknown" and fl.add(2, 1.0)  # taken on afresh


def test_a_restart_shows_in_the_boot_clock_and_vehicle_time_goes_on() -> None:
    radio, v = Radio(1), Vehicle(1, HOME)
    for t in (50.0, 50.2, 50.4):
        v.handle(radio.frame(position(t, HOME.lat, HOME.lon)), "a", t)
    v.handle(radio.frame(position(0.5, HOME.lat, HOME.lon)), "a", 51.0)  # one stale frame: no restart
    v.handle(radio.frame(position(50.6, HOME.lat, HOME.lon)), "a", 51.1)
    assert v.reboots == 0 and v.t_s == 50.6
    v.handle(radio.frame(position(0.3, HOME.lat, HOME.lon, 0.0)), "a", 60.0)
    v.handle(radio.frame(position(0.5, HOME.lat, HOME.lon, 0.0)), "a", 60.2)
    assert v.reboots == 1
    assert v.fix is not None and v.fix.t_s > 50.6 and v.t_s == v.fix.t_s
    v.handle(radio.frame(position(1.5, HOME.lat, HOME.lon, 0.0)), "a", 61.2)
    assert v.reboots == 1 and abs(v.t_s - (50.6 + 1.2)) < 0.01


def test_a_restarted_gcs_reads_the_mission_back_over_udp_instead_of_planning(tmp_path: Path) -> None:
    sc = small_scenario(n=1, target_x=400.0)
    stub = StubProc(sc, tmp_path, 5.0)
    logs: list[str] = []
    try:
        with service(sc, stub.base) as first:
            assert step_until(first, lambda: uploaded(first, 1), 30.0), first.uploader.counters
            path = first.controller.paths[1].copy()
        with service(sc, stub.base) as second:  # the first is gone: a new GCS on new sockets
            second.log = logs.append
            assert step_until(second, lambda: second.started, 20.0), logs
            assert sorted(second.recovered) == [1]
            assert np.allclose(second.controller.paths[1], path, atol=0.05)
            step_until(second, lambda: False, 1.0)
            v = second.swarm.vehicles[1]
            assert second.uploader.counters["done"] == 0, "a new mission was sent over the one on board"
            assert v.mode == "AUTO" and v.fix is not None and v.fix.vx > 1.0  # still flying it, east
    finally:
        stub.stop()
    assert any("downloaded 1 missions" in s for s in logs), logs
    assert not any("first plan" in s for s in logs), logs


