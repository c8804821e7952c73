"""The mode keeper (gcs.fleet.modes): one DO_SET_MODE with its tries, the keeper's own
commands ended by ACK or by the heartbeat, and the hold flag every part reads."""
from __future__ import annotations

from typing import Any

from gcs.control.controller import ControlParams, Controller
from gcs.fleet.autopilot import ARDUCOPTER
from gcs.fleet.events import ModeNotSet, ModeSet
from gcs.fleet.modes import ModeKeeper, ModeRetry
from gcs.fleet.takeoff import Flight
from gcs.fleet.uploader import Uploader
from tests.fleet.helpers import M, Radio, heartbeat


def _ack(result: int) -> Any:
    return Radio(1).frame(M.MAVLink_command_ack_message(M.MAV_CMD_DO_SET_MODE, result, 0, 0, 255, 190))


def _sends(out: list[Any]) -> list[Any]:
    return [m for m in out if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE]


def test_a_mode_command_is_tried_with_pauses_doubling_then_reported_not_set() -> None:
    cmd = ModeKeeper().command(1, 1, ARDUCOPTER.auto, ModeRetry(attempts=3, pause_s=0.5))
    starts = [0.0] if _sends(cmd.start(0.0)) else []
    now, events = 0.0, []
    while not cmd.done and now < 10.0:
        cmd.handle_message(_ack(M.MAV_RESULT_DENIED), now)
        now = round(now + 0.05, 2)
        starts += [now] * len([m for m in _sends(cmd.handle_timer(now)) if m.confirmation == 0])
        events += cmd.poll_events()
    assert starts == [0.0, 0.5, 1.5], starts
    assert [type(e) for e in events] == [ModeNotSet] and events[0].attempts == 3 and cmd.next_timer() is None
    assert _sends(cmd.start(0.0))[0].param2 == ARDUCOPTER.auto


def test_the_keepers_own_command_ends_on_the_heartbeat_showing_the_mode() -> None:
    keeper = ModeKeeper()
    assert len(_sends([m for _, m in keeper.set_mode(1, 1, ARDUCOPTER.loiter, 0.0)])) == 1
    assert keeper.pending(1)
    keeper.handle_message(1, Radio(1).frame(heartbeat(ARDUCOPTER.loiter, armed=True)), 0.2)
    assert not keeper.pending(1) and keeper.counters["mode_seen"] == 1
    assert [type(e) for e in keeper.poll_events()] == [ModeSet]


def test_one_hold_flag_read_by_the_controller_uploader_and_take_off() -> None:
    keeper = ModeKeeper()
    ctl = Controller(ControlParams(target=(100.0, 0.0)), None, held=keeper.is_held)
    up, fl = Uploader(modes=keeper), Flight(30.0, modes=keeper)
    assert keeper.hold() and not keeper.hold()  # held once
    assert ctl.held and up.held and fl.modes.held
    keeper.set_mode(1, 1, ARDUCOPTER.loiter, 0.0)
    assert keeper.release() and not keeper.release()
    assert not ctl.held and not up.held and not keeper.pending(1)  # a LOITER left running would stop it again
