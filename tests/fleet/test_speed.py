"""The speed keeper (``gcs.fleet.speed``), sans-IO with real MAVLink frames: what it tells a
vehicle, when, and what it makes of the speed the vehicle reports."""
from __future__ import annotations

from typing import Any

from gcs.fleet.autopilot import ARDUCOPTER
from gcs.fleet.events import SpeedNotSet, SpeedSet, SpeedTooFast
from gcs.fleet.speed import FAST_SPAN_S, SETTLE_S, SpeedKeeper
from gcs.protocol.mission_types import DIALECT as M
from tests.fleet.helpers import Radio, heartbeat, position

AUTO, GUIDED, LOITER = ARDUCOPTER.auto, ARDUCOPTER.guided, ARDUCOPTER.loiter


def _keeper(enabled: bool = True) -> SpeedKeeper:
    return SpeedKeeper(5.0, lambda sysid: ARDUCOPTER, enabled=enabled)


def _speed_commands(out: list[tuple[int, Any]]) -> list[tuple[int, float, float, float]]:
    return [(s, m.param1, m.param2, m.param3) for s, m in out
            if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_CHANGE_SPEED]


def _ack(result: int = M.MAV_RESULT_ACCEPTED) -> Any:
    return Radio(1).frame(M.MAVLink_command_ack_message(M.MAV_CMD_DO_CHANGE_SPEED, result, 0, 0, 255, 190))


def _fly(k: SpeedKeeper, radio: Radio, t0: float, seconds: float, speed: float, now: float) -> list[tuple[int, Any]]:
    """Position reports at 5 Hz heading north at ``speed``."""
    out: list[tuple[int, Any]] = []
    for i in range(int(seconds * 5)):
        t = t0 + i / 5
        out += k.handle_message(1, 1, radio.frame(position(t, 36.0, 127.0, vn=speed)), now, t, True)
    return out


def test_each_entry_into_auto_or_guided_is_told_the_cruise_as_ground_speed() -> None:
    k, r = _keeper(), Radio(1)
    assert k.handle_message(1, 1, r.frame(heartbeat(LOITER, armed=True)), 0.0, 1.0, True) == []
    sent = k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 1.0, True)
    assert _speed_commands(sent) == [(1, 1.0, 5.0, -1.0)]  # ground speed, 5 m/s, throttle unchanged
    assert k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.1, 1.1, True) == []  # still AUTO: once
    k.handle_message(1, 1, _ack(), 0.2, 1.2, True)
    assert [type(e) for e in k.poll_events()] == [SpeedSet] and k.told[1] == 5.0
    assert _speed_commands(k.handle_message(1, 1, r.frame(heartbeat(GUIDED, armed=True)), 1.0, 2.0, True))  # reposition
    assert not _speed_commands(k.handle_message(1, 1, r.frame(heartbeat(AUTO)), 2.0, 3.0, False))  # on the ground


def test_a_vehicle_measured_faster_than_told_is_alerted_told_again_and_planned_at_its_speed() -> None:
    k, r = _keeper(), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    k.handle_message(1, 1, _ack(), 0.1, 0.1, True)
    early = _fly(k, r, 0.2, SETTLE_S - 0.5, 10.0, 1.0)  # still decelerating: not held to it yet
    assert not _speed_commands(early)
    brief = _fly(k, r, SETTLE_S, FAST_SPAN_S - 0.4, 10.0, 1.5)  # too fast, but not for long yet
    assert not _speed_commands(brief)
    again = _fly(k, r, SETTLE_S + FAST_SPAN_S - 0.4, 1.0, 10.0, 2.0)  # it ignores the command and flies 10 m/s
    assert _speed_commands(again) == [(1, 1.0, 5.0, -1.0)]
    assert any(isinstance(e, SpeedTooFast) and e.measured_mps == 10.0 for e in k.poll_events())
    assert any("flies 10.0 m/s, told 5.0 m/s: told again; planned at 10.0 m/s" in a for a in k.alerts)
    assert k.plan_speed() == 10.0 and k.cruise(1) == 10.0
    assert not _speed_commands(_fly(k, r, SETTLE_S + FAST_SPAN_S + 0.6, 1.0, 10.0, 2.5))  # no second telling within RETRY_S


def test_a_vehicle_still_accelerating_when_found_too_fast_is_said_and_planned_at_its_cruise() -> None:
    # speed commands off: the vehicle flies its own 8 m/s. Found too fast while the span that proves it
    # still holds its acceleration (6.5 m/s), it is said to fly, and planned at, what it flies now
    k, r = _keeper(enabled=False), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)  # held to it SETTLE_S on
    _fly(k, r, 0.0, SETTLE_S + 0.4, 6.5, 0.5)
    _fly(k, r, SETTLE_S + 0.4, FAST_SPAN_S, 8.0, 1.0)
    assert any(isinstance(e, SpeedTooFast) and e.measured_mps == 8.0 for e in k.poll_events())
    assert any("flies 8.0 m/s, told 5.0 m/s: speed commands are off (command_speed); planned at 8.0 m/s" in a
               for a in k.alerts), k.alerts
    assert k.plan_speed() == 8.0


def test_a_second_too_fast_after_a_mode_change_is_not_held_against_the_vehicle() -> None:
    # ArduCopter forgets a commanded speed on entering AUTO; the GCS learns of the new mode from
    # the next heartbeat (1 Hz) and tells the speed again: the second in between is not an alert
    k, r = _keeper(), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    k.handle_message(1, 1, _ack(), 0.1, 0.1, True)
    assert not _speed_commands(_fly(k, r, 0.2, SETTLE_S + 1.0, 5.0, 1.0))
    assert not _speed_commands(_fly(k, r, SETTLE_S + 1.2, 1.0, 10.0, 2.0))
    assert not k.alerts


def test_a_vehicle_at_the_speed_told_is_planned_at_the_speed_told() -> None:
    k, r = _keeper(), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    assert not _speed_commands(_fly(k, r, 0.2, 6.0, 4.9, 1.0))
    assert k.plan_speed() == 5.0 and k.cruise(1) == 4.9


def test_a_refusal_is_an_alert_and_the_plan_keeps_the_measured_speed() -> None:
    k, r = _keeper(), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    k.handle_message(1, 1, _ack(M.MAV_RESULT_UNSUPPORTED), 0.1, 0.1, True)
    ev = k.poll_events()
    assert [type(e) for e in ev] == [SpeedNotSet] and ev[0].result == M.MAV_RESULT_UNSUPPORTED
    assert any("DO_CHANGE_SPEED 5.0 m/s not set: MAV_RESULT_UNSUPPORTED" in a for a in k.alerts)


def test_a_caution_tells_every_flying_vehicle_and_the_end_restores_the_planned_cruise() -> None:
    k = _keeper()
    sent = k.set_target(2.0, 0.0, "caution", [(1, 1, 5.0), (2, 1, 5.0)])
    assert [(s, p2) for s, _, p2, _ in _speed_commands(sent)] == [(1, 2.0), (2, 2.0)]
    assert k.target_mps == 2.0 and k.plan_speed() == 2.0
    back = k.set_target(None, 1.0, "caution ended", [(1, 1, 6.0)])
    assert [p2 for _, _, p2, _ in _speed_commands(back)] == [5.0] and k.target_mps == 5.0


def test_with_speed_commands_off_nothing_is_sent_and_the_cruise_is_still_measured() -> None:
    k, r = _keeper(enabled=False), Radio(1)
    assert k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True) == []
    assert not _speed_commands(_fly(k, r, 0.2, SETTLE_S + 2.0, 10.0, 1.0))
    assert k.plan_speed() == 10.0
    assert any("speed commands are off" in a for a in k.alerts)


def _cmd_ack(command: int, result: int = M.MAV_RESULT_ACCEPTED) -> Any:
    return Radio(1).frame(M.MAVLink_command_ack_message(command, result, 0, 0, 255, 190))


def test_a_mode_entered_by_an_accepted_command_is_told_the_speed_at_once_not_at_the_next_heartbeat() -> None:
    """ArduCopter flies WPNAV_SPEED from the moment it enters AUTO or GUIDED: the ACK of the command that
    put it there is the earliest the GCS knows, a heartbeat may come a second later."""
    asked: dict[int, int] = {}
    k, r = SpeedKeeper(5.0, lambda sysid: ARDUCOPTER, asked_mode=asked.get), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 1.0, True)
    k.handle_message(1, 1, _ack(), 0.1, 1.1, True)
    k.target_mps = 2.0  # a caution told since
    # an urgent re-plan: the DO_REPOSITION's ACK, in AUTO: it is in GUIDED now
    assert _speed_commands(k.handle_message(1, 1, _cmd_ack(M.MAV_CMD_DO_REPOSITION), 1.0, 2.0, True)) == [(1, 1.0, 2.0, -1.0)]
    assert not _speed_commands(k.handle_message(1, 1, r.frame(heartbeat(GUIDED, armed=True)), 1.1, 2.1, True))  # told
    assert not _speed_commands(k.handle_message(1, 1, _cmd_ack(M.MAV_CMD_DO_REPOSITION), 1.2, 2.2, True))  # already GUIDED
    asked[1] = AUTO  # the mission is on board: back to AUTO
    assert _speed_commands(k.handle_message(1, 1, _cmd_ack(M.MAV_CMD_DO_SET_MODE), 2.0, 3.0, True)) == [(1, 1.0, 2.0, -1.0)]
    assert not _speed_commands(k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 2.1, 3.1, True))
    asked[1] = LOITER  # the operator's hold: LOITER takes no speed
    assert not _speed_commands(k.handle_message(1, 1, _cmd_ack(M.MAV_CMD_DO_SET_MODE), 3.0, 4.0, True))
    asked[1] = GUIDED
    refused = _cmd_ack(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_DENIED)
    assert not _speed_commands(k.handle_message(1, 1, refused, 4.0, 5.0, True))
    assert not _speed_commands(k.handle_message(1, 1, _cmd_ack(M.MAV_CMD_DO_SET_MODE), 5.0, 6.0, False))  # on the ground


def test_a_caution_with_a_speed_for_each_vehicle_tells_each_its_own_and_only_those_that_changed() -> None:
    k, r1, r2 = _keeper(), Radio(1), Radio(2)
    for sysid, r in ((1, r1), (2, r2)):
        k.handle_message(sysid, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 1.0, True)
        k.handle_message(sysid, 1, Radio(sysid).frame(M.MAVLink_command_ack_message(M.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, 255, 190)), 0.1, 1.1, True)
    flying = [(1, 1, 2.0), (2, 1, 2.0)]
    sent = k.set_target(1.2, 1.0, "caution", flying, {1: 1.2, 2: 3.5})
    assert sorted(_speed_commands(sent)) == [(1, 1.0, 1.2, -1.0), (2, 1.0, 3.5, -1.0)]
    assert k.target(1) == 1.2 and k.target(2) == 3.5 and k.told_speed(2) == 3.5 and k.plan_speed([1, 2]) == 3.5
    for sysid, speed in ((1, 1.2), (2, 3.5)):
        k.handle_message(sysid, 1, Radio(sysid).frame(M.MAVLink_command_ack_message(M.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0, 255, 190)), 1.1, 2.1, True)
    again = k.set_target(1.2, 2.0, "caution", flying, {1: 1.2, 2: 4.5})  # only vehicle 2's changed
    assert _speed_commands(again) == [(2, 1.0, 4.5, -1.0)]
    back = k.set_target(None, 3.0, "caution ended", flying)  # the planned cruise, to all
    assert sorted(_speed_commands(back)) == [(1, 1.0, 5.0, -1.0), (2, 1.0, 5.0, -1.0)] and k.target(2) == 5.0


def test_an_ack_to_another_ground_station_is_no_entry_and_a_failed_telling_is_told_again() -> None:
    asked = {1: AUTO}
    k, r = SpeedKeeper(5.0, lambda sysid: ARDUCOPTER, asked_mode=asked.get), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(LOITER, armed=True)), 0.0, 1.0, True)
    other = Radio(1).frame(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED, 0, 0, 250, 190))
    assert not _speed_commands(k.handle_message(1, 1, other, 0.1, 1.1, True))  # another GCS's mode change
    assert _speed_commands(k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.2, 1.2, True))  # seen: told
    k.handle_message(1, 1, _ack(M.MAV_RESULT_FAILED), 0.3, 1.3, True)  # ... and it refused
    flying = [(1, 1, 2.0)]
    k.set_target(5.0, 1.0, "caution", flying, {1: 2.0})
    k.handle_message(1, 1, _ack(M.MAV_RESULT_FAILED), 1.1, 2.1, True)  # 2 m/s refused too
    assert _speed_commands(k.set_target(5.0, 2.0, "caution", flying, {1: 2.0})) == [(1, 1.0, 2.0, -1.0)]  # not taken: again


def test_a_vehicle_slowing_for_a_corner_is_not_told_again() -> None:
    # braking for a sharp turn at 2.5 m/s/s and speeding up again: 2-3 s below 4 m/s, told 5 (CI: the paper
    # swarm as PX4 on a loaded machine was alerted "flies 3.1 m/s, told 5.0 m/s: told again")
    k, r = _keeper(), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    k.handle_message(1, 1, _ack(), 0.1, 0.1, True)
    assert not _speed_commands(_fly(k, r, 0.2, SETTLE_S - 1.0, 5.0, 1.0))
    # it brakes as it settles: the span it is held to from then on never sees its cruise again until out of the turn
    corner = [5.0 - 0.5 * i for i in range(9)] + [1.0] * 3 + [1.0 + 0.5 * i for i in range(9)]  # 5 -> 1 -> 5 m/s, 4.2 s
    out: list[tuple[int, Any]] = []
    for i, v in enumerate(corner):
        t = SETTLE_S - 0.6 + i / 5
        out += k.handle_message(1, 1, r.frame(position(t, 36.0, 127.0, vn=v)), 2.0, t, True)
    assert not _speed_commands(out) and k.counters["too_slow"] == 0, k.alerts


def test_a_vehicle_flying_slower_than_told_is_told_again_but_not_one_holding_a_point() -> None:
    # A COMMAND_ACK names the command, not its speed: a slow-down's ACK taken for a newer speed's, the newer
    # command lost on a jammed link, and the vehicle crawls on at the old speed (sweep seed 2, scenario 2006)
    k, r = _keeper(), Radio(1)
    k.handle_message(1, 1, r.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    k.handle_message(1, 1, _ack(), 0.1, 0.1, True)  # 5 m/s, taken
    assert not _speed_commands(_fly(k, r, 0.2, SETTLE_S - 0.5, 1.2, 1.0))  # still settling: not held to it
    again = _fly(k, r, SETTLE_S, FAST_SPAN_S + 0.4, 1.2, 2.0)  # crawling at 1.2 m/s, told 5
    assert _speed_commands(again) == [(1, 1.0, 5.0, -1.0)]
    assert any("flies 1.2 m/s, told 5.0 m/s: told again" in a for a in k.alerts)
    k.handle_message(1, 1, _ack(), 2.5, 2.5, True)
    assert not _speed_commands(_fly(k, r, SETTLE_S + FAST_SPAN_S + 0.6, 1.0, 1.2, 2.6))  # no second telling within RETRY_S
    hover, hr = _keeper(), Radio(1)  # arrived: holding its last waypoint in AUTO
    hover.handle_message(1, 1, hr.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    hover.handle_message(1, 1, _ack(), 0.1, 0.1, True)
    assert not _speed_commands(_fly(hover, hr, 0.2, SETTLE_S + FAST_SPAN_S + 2.0, 0.1, 1.0))
    told = _keeper()  # a caution told it 1.2 m/s, and it flies that: nothing to correct
    tr = Radio(1)
    told.handle_message(1, 1, tr.frame(heartbeat(AUTO, armed=True)), 0.0, 0.0, True)
    told.handle_message(1, 1, _ack(), 0.1, 0.1, True)
    told.set_target(1.2, 0.2, "caution", [(1, 1, 0.2)])
    told.handle_message(1, 1, _ack(), 0.3, 0.3, True)
    assert not _speed_commands(_fly(told, tr, 0.4, SETTLE_S + FAST_SPAN_S + 2.0, 1.2, 1.0))
