"""Operator hold, resume and retarget against the service's own commands (issue 6 review
findings 1, 2, 3, 7, 8, 11, 12, 15), sans-IO: a ``Service`` with no worker thread, vehicles
set up in its swarm, and what it would send read off ``_send_all``. Every MAVLink message
checked is a real pymavlink message; the vehicles' replies are packed and parsed with the
vehicle's system id, as on a link.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from gcs.app.config import parse_config
from gcs.control.controller import ControlParams, Controller, VehicleView
from gcs.app.orders import COPTER_AUTO, COPTER_LOITER, Operations
from gcs.edge.operator_channel import OperatorCommand
from gcs.protocol.mission import waypoint
from gcs.protocol.mission_types import DIALECT as M
from gcs.app.service import Service
from gcs.fleet.uploader import COMMAND_TRIES, Uploader
from gcs.fleet.vehicle import Fix, Vehicle
from models.estimator.snapshot import Estimate, Snapshot

GUIDED = 4


def _service(**overrides: Any) -> tuple[Service, Operations, list[tuple[int, Any]]]:
    svc = Service(parse_config({"endpoints": [{"url": "udpout:127.0.0.1:9"}], **overrides}, env={}), (), None,
                  threaded=False)
    sent: list[tuple[int, Any]] = []
    svc._send_all = sent.extend  # type: ignore[method-assign]  # what the service would send, in order
    ops = svc.operator = Operations(svc)
    svc.started = True
    return svc, ops, sent


def _vehicle(svc: Service, sysid: int, x: float, y: float, mode: int, ready: bool = True, mission: bool = True) -> Vehicle:
    v = svc.swarm.vehicles[sysid] = Vehicle(sysid, svc.home)
    v.fix = Fix(10.0, x, y, 30.0, svc.home.lat, svc.home.lon, 0.0, 0.0)
    v.custom_mode, v.armed = mode, True
    svc.flight.add(sysid, 0.0)
    if ready:
        svc.flight.seqs[sysid].phase = "ready"  # taken off (gcs.fleet.takeoff's sequence done)
    if mission:
        svc.uploader.adopt(sysid, [waypoint(0, svc.home.lat, svc.home.lon, 0.0)], 1)
        svc.controller.goals[sysid] = (300.0, 10.0 * sysid)
        svc.controller.paths[sysid] = np.array([[300.0, 10.0 * sysid]])
        svc.controller.versions[sysid] = 1
    return v


def _modes_set(sent: list[tuple[int, Any]]) -> list[tuple[int, int]]:
    """(sysid, custom mode) of every DO_SET_MODE sent."""
    return [(s, int(m.param2)) for s, m in sent
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE]


def _from(sysid: int, msg: Any) -> Any:
    """``msg`` as the GCS hears it from vehicle ``sysid`` (packed and parsed)."""
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mav.parse_char(msg.pack(mav))


def _cmd(ops: Operations, name: str, target: tuple[float, float] | None = None) -> tuple[bool, str]:
    return ops.apply(OperatorCommand(name, "t", f"n-{name}-{len(ops.applied)}", 0.0, target))


def test_a_hold_stops_the_services_own_auto_repositions_and_uploads() -> None:
    svc, ops, sent = _service()
    _vehicle(svc, 1, 10.0, 50.0, GUIDED)  # idle in GUIDED: _guide would send it AUTO
    v2 = _vehicle(svc, 2, 20.0, 0.0, COPTER_LOITER)
    # vehicle 2: an urgent upload running (reposition first), AUTO to follow
    svc._start_upload(2, [(30.0, 0.0), (60.0, 0.0)], 2, "replan", 0.0, 10.0, urgent=True)
    assert svc.uploader.running[2].kind == "reposition"
    assert _cmd(ops, "hold")[0]
    ops.poll(0.0)
    sent.clear()
    assert 2 in svc.uploader.running and svc.uploader.running[2].kind == "upload"  # the reposition dropped
    for now in (100.0, 101.5, 103.0):
        svc._guide(now)
    v2.fix = Fix(11.0, 30.0, 0.0, 30.0, svc.home.lat, svc.home.lon, 0.0, 0.0)  # at the reposition point
    svc._guide(103.5)
    assert svc.uploader.resumes == 0 and _modes_set(sent) == []
    assert not any(m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_REPOSITION for _, m in sent)
    # a tick's uploads that land while held are not started, and go out after the resume
    from gcs.control.controller import Decision, MissionRequest
    svc._apply(12.0, 104.0, Decision(t=12.0, uploads=[MissionRequest(1, [(40.0, 40.0)], "replan", 2, True)]), 0.0)
    assert svc.uploader.active_version(1) == 1 and not svc.uploader.busy(1)
    assert svc.controller.unsent == {1: "replan"}
    ok, reason = _cmd(ops, "resume")
    assert ok and "[1, 2]" in reason, reason
    d = svc.controller.tick(13.0, None, svc._views(), False)  # the next tick plans it afresh
    assert [(r.sysid, r.reason) for r in d.uploads] == [(1, "replan")] and not svc.controller.unsent


def test_a_request_for_a_vehicle_that_restarted_since_the_tick_began_is_not_started() -> None:
    from gcs.control.controller import Decision, MissionRequest

    svc, _, sent = _service()
    _vehicle(svc, 1, 10.0, 0.0, GUIDED, ready=False)  # taking off again
    svc._apply(12.0, 1.0, Decision(t=12.0, uploads=[MissionRequest(1, [(40.0, 40.0)], "operator", 2, True)]), 0.0)
    assert sent == [] and not svc.uploader.busy(1) and svc.controller.unsent == {1: "operator"}


def test_an_upload_landing_during_a_hold_is_made_current_without_auto() -> None:
    up = Uploader()
    items = [waypoint(i, 47.0, 8.0, 30.0) for i in range(3)]
    out = up.upload(1, items, 1, in_flight=False, now=0.0)  # a first mission: AUTO + MISSION_START to follow
    assert [m.get_type() for _, m in out] == ["MISSION_COUNT"]
    up.hold(True, 0.0)
    sent = []
    for i in range(3):
        sent += up.handle_message(1, _from(1, M.MAVLink_mission_request_int_message(255, 190, i, 0)), 0.1)
    sent += up.handle_message(1, _from(1, M.MAVLink_mission_ack_message(255, 190, 0, 0)), 0.2)
    assert not [m for _, m in sent if m.get_type() == "COMMAND_LONG"]  # no AUTO, no MISSION_START
    assert [m.get_type() for _, m in sent][-1] in ("MISSION_SET_CURRENT", "COMMAND_LONG", "MISSION_ITEM_INT")
    assert up.resume_auto(1, 0.3) == [] and up.step_guided(1, 0.3) == []


def test_resume_leaves_arrived_vehicles_out_and_an_auto_denied_is_alerted_and_sent_again() -> None:
    svc, ops, sent = _service()
    _vehicle(svc, 1, 300.0, 10.0, COPTER_LOITER)
    _vehicle(svc, 2, 100.0, 0.0, COPTER_LOITER)
    svc.controller.arrived.add(1)
    svc._snapshot_controller()
    assert _cmd(ops, "hold")[0]
    ops.poll(1.0)
    sent.clear()
    ok, reason = _cmd(ops, "resume")
    out = ops.poll(1.0)
    assert ok and "[2]" in reason, reason
    assert _modes_set(out) == [(2, COPTER_AUTO)]  # not vehicle 1: AUTO would restart its finished mission
    ack = M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, 0, 0, 255, 190)
    ops.handle_message(2, _from(2, ack), 1.1)
    assert ops.counters["mode_failed"] == 1 and 2 not in ops.modes
    svc._record(12.0, __import__("gcs.control.controller", fromlist=["Decision"]).Decision(t=12.0))
    assert "sysid 2: mode AUTO not set: MAV_RESULT_DENIED" in svc.record.alerts
    # left in LOITER with its mission, not held, not arrived: told AUTO again by the service
    svc._guide(1.2)
    svc._guide(2.5)
    assert _modes_set(sent) == [(2, COPTER_AUTO)]


def test_a_vehicle_refusing_loiter_is_told_again_less_and_less_often() -> None:
    svc, ops, sent = _service()
    _vehicle(svc, 1, 100.0, 0.0, COPTER_AUTO)
    assert _cmd(ops, "hold")[0]
    times = []
    now = 0.0
    while now < 30.0:
        for s, m in ops.poll(now):
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE and m.confirmation == 0:
                times.append(now)
        if 1 in ops.modes:  # DENIED at once
            ack = M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, 0, 0, 255, 190)
            ops.handle_message(1, _from(1, ack), now)
        now += 0.1
    gaps = np.diff(times)
    assert 4 <= len(times) <= 8, times  # 1, 2, 4, 8, 8, ... s apart: not every second for 30 s
    assert gaps[-1] > gaps[0] * 4
    assert len(ops.mode_failures) == len(times) and ops.mode_failures.maxlen is not None


def test_a_failed_mode_command_is_retried_after_a_pause_a_few_times_then_given_up() -> None:
    up = Uploader()
    up.adopt(1, [waypoint(0, 47.0, 8.0, 0.0)], 1)
    out = up.resume_auto(1, 0.0)
    starts = [0.0]
    now = 0.0
    for _ in range(200):
        denied = M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED, 0, 0, 255, 190)
        out = up.handle_message(1, _from(1, denied), now)
        starts += [now] * len([m for _, m in out if m.get_type() == "COMMAND_LONG"])
        now += 0.05
        out = up.handle_timer(now)
        starts += [now] * len([m for _, m in out if m.get_type() == "COMMAND_LONG" and m.confirmation == 0])
        if not up.busy(1):
            break
    assert len(starts) == COMMAND_TRIES and starts[1] - starts[0] >= 0.5, starts
    assert (1, "gave up", 1) in up.events and not up.busy(1)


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
    # the service refuses it in the reply when it can tell: every vehicle lost
    svc, ops, _ = _service()
    _vehicle(svc, 1, 0.0, 0.0, COPTER_AUTO).lost = True
    ok, reason = _cmd(ops, "set-target", (50.0, 50.0))
    assert not ok and "lost" in reason and svc.controller.target == (300.0, 0.0)


def test_a_tick_that_raises_is_counted_and_alerted_once_and_the_loop_goes_on() -> None:
    svc, _, _ = _service()
    _vehicle(svc, 1, 0.0, 0.0, COPTER_AUTO)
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


def test_a_hold_restored_by_a_restarted_gcs_is_the_operators_to_resume() -> None:
    svc, ops, sent = _service()
    _vehicle(svc, 1, 100.0, 0.0, COPTER_LOITER)
    svc.controller.hold()  # what gcs.fleet.takeover does for vehicles found in LOITER
    ops.poll(0.0)
    assert ops.held and svc.uploader.held and svc.uploader.resume_auto(1, 0.0) == []
    ok, reason = _cmd(ops, "resume")
    assert ok and "[1]" in reason and not svc.controller.held and not svc.uploader.held
    assert _modes_set(ops.poll(0.0)) == [(1, COPTER_AUTO)]
