"""Operator hold, resume and retarget against the station's own commands (issue 6 review
findings 1, 2, 3, 7, 8, 11, 12, 15), sans-IO: a ``gcs.fleet.station.Station`` with a fake
clock (``now`` passed in) and no sockets, vehicles set up in its swarm, and what it would
send read off what its methods return. Every MAVLink message checked is a real pymavlink
message; the vehicles' replies are packed and parsed with the vehicle's system id, as on
a link. The hold flag is the mode keeper's alone (``gcs.fleet.modes``): the controller, the
uploader and the operator commands read it there.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from gcs.app.assembly import make_station, operations_for
from gcs.app.config import parse_config
from gcs.app.orders import Operations
from gcs.app.service import Service
from gcs.control.controller import ControlParams, Controller, Decision, MissionRequest, VehicleView
from gcs.edge.operator_channel import OperatorCommand
from gcs.fleet.autopilot import ARDUCOPTER
from gcs.fleet.events import UploadGaveUp
from gcs.fleet.plan import MissionPlan
from gcs.fleet.station import Station
from gcs.fleet.uploader import COMMAND_TRIES, Uploader
from gcs.fleet.vehicle import Fix, Vehicle
from gcs.protocol.mission import waypoint
from gcs.protocol.mission_types import DIALECT as M
from models.estimator.snapshot import Estimate, Snapshot
from models.world.geo import Home
from tests.fleet.helpers import Radio, heartbeat, position

AUTO, GUIDED, LOITER = ARDUCOPTER.auto, ARDUCOPTER.guided, ARDUCOPTER.loiter
Out = list[tuple[int, Any]]


def _config(**overrides: Any) -> Any:
    return parse_config({"endpoints": [{"url": "udpout:127.0.0.1:9"}], **overrides}, env={})


def _station(started: bool = True, **overrides: Any) -> tuple[Station, Operations]:
    cfg = _config(**overrides)
    st = make_station(cfg)
    st.started = started
    return st, operations_for(st, cfg)


def _vehicle(st: Station, sysid: int, x: float, y: float, mode: int, ready: bool = True, mission: bool = True) -> Vehicle:
    v = st.swarm.vehicles[sysid] = Vehicle(sysid, st.home)
    v.fix = Fix(10.0, x, y, 30.0, st.home.lat, st.home.lon, 0.0, 0.0)
    v.custom_mode, v.armed = mode, True
    st.flight.add(sysid, 0.0)
    if ready:
        st.flight.seqs[sysid].phase = "ready"  # taken off (gcs.fleet.takeoff's sequence done)
    if mission:
        st.uploader.adopt(sysid, [waypoint(0, st.home.lat, st.home.lon, 0.0)], 1)
        st.controller.adopt({sysid: ((300.0, 10.0 * sysid), np.array([[300.0, 10.0 * sysid]]))})
    return v


def _modes_set(sent: Out) -> list[tuple[int, int]]:
    """(sysid, custom mode) of every DO_SET_MODE sent."""
    return [(s, int(m.param2)) for s, m in sent
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE]


def _from(sysid: int, msg: Any) -> Any:
    """``msg`` as the GCS hears it from vehicle ``sysid`` (packed and parsed)."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mav.parse_char(msg.pack(mav))


def _cmd(ops: Operations, name: str, target: tuple[float, float] | None = None) -> tuple[bool, str]:
    return ops.apply(OperatorCommand(name, "t", f"n-{name}-{len(ops.applied)}", 0.0, target))


def _denied() -> Any:
    return M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, 0, 0, 255, 190)


def test_a_hold_stops_the_stations_own_auto_repositions_and_uploads() -> None:
    st, ops = _station()
    sent: Out = []
    _vehicle(st, 1, 10.0, 50.0, GUIDED)  # idle in GUIDED: the station's guiding would send it AUTO
    v2 = _vehicle(st, 2, 20.0, 0.0, LOITER)
    # vehicle 2: an urgent upload running (reposition first), AUTO to follow
    sent += st.start_upload(2, [(30.0, 0.0), (60.0, 0.0)], 2, "replan", 10.0, 0.0, urgent=True)
    assert st.uploader.running[2].kind == "reposition"
    assert _cmd(ops, "hold")[0]
    ops.poll(0.0)
    sent.clear()
    assert 2 in st.uploader.running and st.uploader.running[2].kind == "upload"  # the reposition dropped
    for now in (100.0, 101.5, 103.0):
        sent += st._guide(now)
    v2.fix = Fix(11.0, 30.0, 0.0, 30.0, st.home.lat, st.home.lon, 0.0, 0.0)  # at the reposition point
    sent += st._guide(103.5)
    assert st.uploader.resumes == 0 and _modes_set(sent) == []
    assert not any(m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_REPOSITION for _, m in sent)
    # a tick's uploads that land while held are not started, and go out after the resume
    sent += st.apply(12.0, 104.0, Decision(t=12.0, uploads=[MissionRequest(1, [(40.0, 40.0)], "replan", 2, True)]))
    assert st.uploader.active_version(1) == 1 and not st.uploader.busy(1)
    assert st.controller.unsent == {1: "replan"}
    ok, reason = _cmd(ops, "resume")
    assert ok and "[1, 2]" in reason, reason
    d = st.controller.tick(13.0, None, st.views(), False)  # the next tick plans it afresh
    assert [(r.sysid, r.reason) for r in d.uploads] == [(1, "replan")] and not st.controller.unsent


def test_a_request_for_a_vehicle_that_restarted_since_the_tick_began_is_not_started() -> None:
    st, _ = _station()
    _vehicle(st, 1, 10.0, 0.0, GUIDED, ready=False)  # taking off again
    sent = st.apply(12.0, 1.0, Decision(t=12.0, uploads=[MissionRequest(1, [(40.0, 40.0)], "operator", 2, True)]))
    assert sent == [] and not st.uploader.busy(1) and st.controller.unsent == {1: "operator"}


def test_an_upload_landing_during_a_hold_is_made_current_without_auto() -> None:
    up = Uploader()
    plan = MissionPlan.of(Home(47.0, 8.0), 30.0, [(0.0, 0.0), (0.0, 0.0)], 1)  # 3 items with home
    out = up.upload(1, plan, in_flight=False, now=0.0)  # a first mission: AUTO + MISSION_START to follow
    assert [m.get_type() for _, m in out] == ["MISSION_COUNT"]
    up.modes.hold()
    up.on_hold(0.0)
    sent = []
    for i in range(3):
        sent += up.handle_message(1, _from(1, M.MAVLink_mission_request_int_message(255, 190, i, 0)), 0.1)
    sent += up.handle_message(1, _from(1, M.MAVLink_mission_ack_message(255, 190, 0, 0)), 0.2)
    assert not [m for _, m in sent if m.get_type() == "COMMAND_LONG"]  # no AUTO, no MISSION_START
    assert [m.get_type() for _, m in sent][-1] in ("MISSION_SET_CURRENT", "COMMAND_LONG", "MISSION_ITEM_INT")
    assert up.resume_auto(1, 0.3) == [] and up.step_guided(1, 0.3) == []


def test_resume_leaves_arrived_vehicles_out_and_an_auto_denied_is_alerted_and_sent_again() -> None:
    st, ops = _station()
    _vehicle(st, 1, 300.0, 10.0, LOITER)
    _vehicle(st, 2, 100.0, 0.0, LOITER)
    st.controller.arrived.add(1)
    st._snapshot_controller()
    assert _cmd(ops, "hold")[0]
    ops.poll(1.0)
    ok, reason = _cmd(ops, "resume")
    out = ops.poll(1.0)
    assert ok and "[2]" in reason, reason
    assert _modes_set(out) == [(2, AUTO)]  # not vehicle 1: AUTO would restart its finished mission
    st.handle_message(2, _from(2, _denied()), 1.1)
    assert st.modes.counters["mode_failed"] == 1 and not st.modes.pending(2)
    assert "sysid 2: mode AUTO not set: MAV_RESULT_DENIED" in st.alerts()  # what the service records and publishes
    # left in LOITER with its mission, not held, not arrived: told AUTO again by the station
    sent = st._guide(1.2) + st._guide(2.5)
    assert _modes_set(sent) == [(2, AUTO)]


def test_a_vehicle_refusing_loiter_is_told_again_less_and_less_often() -> None:
    st, ops = _station()
    _vehicle(st, 1, 100.0, 0.0, AUTO)
    assert _cmd(ops, "hold")[0]
    times = []
    now = 0.0
    while now < 30.0:
        for s, m in ops.poll(now) + st.handle_timer(now):
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE and m.confirmation == 0:
                times.append(now)
        if st.modes.pending(1):  # DENIED at once
            st.handle_message(1, _from(1, _denied()), now)
        now += 0.1
    gaps = np.diff(times)
    assert 4 <= len(times) <= 8, times  # 1, 2, 4, 8, 8, ... s apart: not every second for 30 s
    assert gaps[-1] > gaps[0] * 4
    assert len(st.modes.failures) == len(times) and st.modes.failures.maxlen is not None


def test_a_failed_mode_command_is_retried_after_a_pause_a_few_times_then_given_up() -> None:
    up = Uploader()
    up.adopt(1, [waypoint(0, 47.0, 8.0, 0.0)], 1)
    out = up.resume_auto(1, 0.0)
    starts = [0.0]
    events: list[Any] = []
    now = 0.0
    for _ in range(200):
        out = up.handle_message(1, _from(1, _denied()), now)
        starts += [now] * len([m for _, m in out if m.get_type() == "COMMAND_LONG"])
        now += 0.05
        out = up.handle_timer(now)
        starts += [now] * len([m for _, m in out if m.get_type() == "COMMAND_LONG" and m.confirmation == 0])
        events += up.poll_events()
        if not up.busy(1):
            break
    assert len(starts) == COMMAND_TRIES and starts[1] - starts[0] >= 0.5, starts
    assert UploadGaveUp(1, 1) in events and not up.busy(1)


def _snap(pos: np.ndarray, t: float) -> Snapshot:
    n = len(pos)
    return Snapshot(pos, np.zeros_like(pos), np.zeros(n), np.zeros(n), 20.0, 0.5, 1.0, 100, t)


class _NoJammer:
    def update(self, s: Snapshot) -> Estimate:
        return Estimate(jammers=[], informative=False)


def test_retarget_sends_missions_to_ready_vehicles_only_and_the_rest_once_ready() -> None:
    ctl = Controller(ControlParams(target=(300.0, 0.0)), _NoJammer())
    pos = np.array([[0.0, -10.0], [0.0, 0.0], [0.0, 10.0]])
    views = lambda ready3, busy=False: [VehicleView(i + 1, float(x), float(y), i < 2 or ready3, 1, False,  # noqa: E731
                                                    ctl.versions.get(i + 1, 0), busy=busy)
                                        for i, (x, y) in enumerate(pos)]
    assert [r.sysid for r in ctl.tick(0.0, _snap(pos, 0.0), views(True), start=True).uploads] == [1, 2, 3]
    ctl.retarget((100.0, 50.0), "abort")
    d = ctl.tick(5.0, _snap(pos, 5.0), views(False), start=False)  # vehicle 3 restarting: on the ground
    assert sorted(r.sysid for r in d.uploads) == [1, 2] and all(r.urgent for r in d.uploads)
    assert set(ctl.goals) == {1, 2, 3} and ctl.unsent == {3: "abort"}
    assert ctl.tick(5.5, _snap(pos, 5.5), views(False), start=False).uploads == []
    d = ctl.tick(6.0, _snap(pos, 6.0), views(True), start=False)  # airborne again
    assert [(r.sysid, r.reason) for r in d.uploads] == [(3, "abort")]
    assert np.allclose(d.uploads[0].waypoints[-1], ctl.goals[3]) and not ctl.unsent


def test_a_retarget_with_every_vehicle_lost_keeps_the_old_slots_and_avoidance() -> None:
    ctl = Controller(ControlParams(target=(300.0, 0.0)), _NoJammer())
    pos = np.array([[0.0, -10.0], [0.0, 10.0]])
    views = [VehicleView(i + 1, float(x), float(y), True, 1) for i, (x, y) in enumerate(pos)]
    ctl.tick(0.0, _snap(pos, 0.0), views, start=True)
    goals = dict(ctl.goals)
    ctl.retarget((50.0, 50.0))
    lost = [VehicleView(v.sysid, v.x, v.y, True, 1, lost=True) for v in views]
    d = ctl.tick(1.0, _snap(pos, 1.0), lost, start=False)
    assert ctl.goals == goals and ctl.params.target == (300.0, 0.0)
    assert any("not applied" in a for a in d.alerts), d.alerts
    # the operator commands refuse it in the reply when they can tell: every vehicle lost
    st, ops = _station()
    _vehicle(st, 1, 0.0, 0.0, AUTO).lost = True
    ok, reason = _cmd(ops, "set-target", (50.0, 50.0))
    assert not ok and "lost" in reason and st.controller.target == (300.0, 0.0)


def test_a_tick_that_raises_is_counted_and_alerted_once_and_the_loop_goes_on() -> None:
    svc = Service(_config(), (), None, threaded=False, clock=lambda: 0.0)
    _vehicle(svc.station, 1, 0.0, 0.0, AUTO)
    calls = []

    def broken(*a: Any, **k: Any) -> Any:
        calls.append(1)
        raise ValueError("geofence min_x > max_x")

    svc.controller.tick = broken  # type: ignore[method-assign]
    for i in range(3):
        svc.next_tick_t = None
        svc.step(max_wait_s=0.0)
    assert len(calls) == 3 and svc.tick_errors == 3
    assert svc.record.alerts.count("control tick failed: ValueError: geofence min_x > max_x") == 1


def test_a_daemon_alerting_without_end_keeps_its_record_bounded() -> None:
    """Issue 13 item 17: record.alerts and the service's once-only set grew with every distinct alert."""
    from gcs.app.report import FIRST_ALERTS, RECENT_ALERTS
    svc = Service(_config(), (), None, threaded=False, clock=lambda: 0.0)
    _vehicle(svc.station, 1, 0.0, 0.0, AUTO)
    n = FIRST_ALERTS + RECENT_ALERTS + 20

    def broken(*a: Any, **k: Any) -> Any:
        raise ValueError(f"failure {svc.tick_errors}")

    svc.controller.tick = broken  # type: ignore[method-assign]
    for _ in range(n):
        svc.next_tick_t = None
        svc.step(max_wait_s=0.0)
    rec = svc.record
    assert svc.tick_errors == n and rec.alerts_total == n
    assert len(rec.alerts) == FIRST_ALERTS and rec.alerts[0] == "control tick failed: ValueError: failure 0"
    assert len(rec.recent_alerts) == RECENT_ALERTS
    assert rec.recent_alerts[-1] == f"control tick failed: ValueError: failure {n - 1}"


def test_a_hold_restored_by_a_restarted_gcs_is_the_operators_to_resume() -> None:
    st, ops = _station()
    _vehicle(st, 1, 100.0, 0.0, LOITER)
    st.modes.hold()  # what gcs.fleet.takeover does for vehicles found in LOITER
    ops.poll(0.0)
    assert ops.held and st.uploader.held and st.controller.held and st.uploader.resume_auto(1, 0.0) == []
    ok, reason = _cmd(ops, "resume")
    assert ok and "[1]" in reason and not st.controller.held and not st.uploader.held
    assert _modes_set(ops.poll(0.0)) == [(1, AUTO)]


def test_start_up_waits_for_discovery_then_plans_once_all_heard_are_up() -> None:
    """The first plan, with a fake clock: not before every vehicle heard is up and the
    discovery time (wall s) is over; then the tick may plan, and does so once."""
    st, _ = _station(started=False, discovery_s=2.0)
    home = st.home
    for sysid in (1, 2):
        radio = Radio(sysid)
        # airborne in a mode that flies no GCS mission (0, STABILIZE): nothing to read back
        st.handle_frame("a", radio.frame(heartbeat(0, armed=True)), 0.1 * sysid)
        st.handle_frame("a", radio.frame(position(50.0, *home.to_global(5.0 * sysid, 0.0), 30.0)), 0.1 * sysid + 0.01)
    assert all(st.flight.ready(s) for s in (1, 2)), "found flying at altitude: up at once"
    assert st.tick_input(50.0, 1.0)[1] is False  # discovery not over
    views, start, snapshot = st.tick_input(50.0, 2.2)
    assert start and snapshot and [v.sysid for v in views] == [1, 2]
    d = st.controller.tick(50.0, None, views, start)
    assert not st.uploader.missions and len(d.uploads) == 2
    out = st.apply(50.0, 2.2, d)
    assert st.started and {s for s, m in out if m.get_type() in ("MISSION_COUNT", "COMMAND_INT")} == {1, 2}
    assert st.tick_input(51.0, 3.0)[1] is False  # started: no second first plan
