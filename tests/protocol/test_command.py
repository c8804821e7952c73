"""Command protocol (GCS side): retries, confirmation, IN_PROGRESS, ACK matching."""
from __future__ import annotations

import pytest

from gcs.protocol.command import (
    CommandAccepted,
    CommandFailed,
    CommandInProgress,
    CommandKey,
    CommandSender,
    CommandTimeouts,
)
from gcs.protocol.mission_types import DIALECT
from tests.protocol.helpers import GCS_IDS, Link, stamp

m = DIALECT
ARM = m.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = m.MAV_CMD_NAV_TAKEOFF


def ack(command: int, result: int, sysid: int = 1, compid: int = 1, progress: int = 0, target=GCS_IDS):
    return stamp(m.MAVLink_command_ack_message(command, result, progress, 0, *target), sysid, compid)


def run_silent(sender: CommandSender, now: float) -> tuple[list, float]:
    out = []
    while (t := sender.next_timer()) is not None:
        now = t
        out += sender.handle_timer(now)
    return out, now


def test_accepted_first_time() -> None:
    s = CommandSender()
    out = s.send_long(1, 1, ARM, [1], 0.0)
    assert out[0].get_type() == "COMMAND_LONG" and out[0].confirmation == 0 and out[0].param1 == 1
    s.handle_message(ack(ARM, m.MAV_RESULT_ACCEPTED), 0.05)
    [ev] = s.poll_events()
    assert ev == CommandAccepted(CommandKey(1, 1, ARM), retries=0, elapsed_s=pytest.approx(0.05))
    assert s.pending == frozenset() and s.next_timer() is None


def test_retries_increment_confirmation_then_time_out() -> None:
    s = CommandSender(timeouts=CommandTimeouts(ack_timeout_s=0.5, max_retries=3))
    first = s.send_long(1, 1, ARM, [1], 0.0)
    resent, end = run_silent(s, 0.0)
    assert [r.confirmation for r in first + resent] == [0, 1, 2, 3]
    assert end == pytest.approx(2.0)
    [ev] = s.poll_events()
    assert isinstance(ev, CommandFailed) and ev.result is None and "3 retries" in ev.reason


def test_command_int_is_resent_unchanged() -> None:
    s = CommandSender(timeouts=CommandTimeouts(ack_timeout_s=0.5, max_retries=1))
    first = s.send_int(2, 1, m.MAV_CMD_DO_REPOSITION, 0.0, params=[-1], x=363725000, y=1273604000, z=30.0)
    resent, _ = run_silent(s, 0.0)
    assert first[0].get_type() == resent[0].get_type() == "COMMAND_INT"
    assert (resent[0].x, resent[0].y, resent[0].z) == (363725000, 1273604000, 30.0)


def test_ack_matched_on_system_component_and_command() -> None:
    s = CommandSender()
    s.send_long(1, 1, ARM, [1], 0.0)
    s.send_long(2, 1, ARM, [1], 0.0)
    s.handle_message(ack(ARM, m.MAV_RESULT_ACCEPTED, sysid=3), 0.1)  # nobody asked system 3
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_ACCEPTED, sysid=1), 0.1)  # another command
    s.handle_message(ack(ARM, m.MAV_RESULT_ACCEPTED, sysid=1, compid=2), 0.1)  # another component
    s.handle_message(ack(ARM, m.MAV_RESULT_ACCEPTED, sysid=1, target=(254, 190)), 0.1)  # another GCS's
    assert s.poll_events() == [] and s.ignored == 4 and len(s.pending) == 2
    s.handle_message(ack(ARM, m.MAV_RESULT_DENIED, sysid=2), 0.2)
    [ev] = s.poll_events()
    assert ev.key == CommandKey(2, 1, ARM) and ev.result == m.MAV_RESULT_DENIED and "DENIED" in ev.reason
    assert s.pending == frozenset({CommandKey(1, 1, ARM)})


def test_in_progress_stops_resending_until_final_ack() -> None:
    s = CommandSender(timeouts=CommandTimeouts(ack_timeout_s=0.5, max_retries=2, in_progress_timeout_s=5.0))
    s.send_long(1, 1, TAKEOFF, [0, 0, 0, 0, 0, 0, 20], 0.0)
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_IN_PROGRESS, progress=40), 0.1)
    assert s.next_timer() == pytest.approx(5.1)
    assert s.handle_timer(3.0) == []
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_IN_PROGRESS, progress=80), 4.0)
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_ACCEPTED), 8.0)
    events = s.poll_events()
    assert [type(e) for e in events] == [CommandInProgress, CommandInProgress, CommandAccepted]
    assert [e.progress for e in events[:2]] == [40, 80]


def test_in_progress_then_silence_fails() -> None:
    s = CommandSender(timeouts=CommandTimeouts(in_progress_timeout_s=2.0))
    s.send_long(1, 1, TAKEOFF, [], 0.0)
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_IN_PROGRESS), 0.1)
    resent, end = run_silent(s, 0.1)
    assert resent == [] and end == pytest.approx(2.1)
    assert isinstance(s.poll_events()[-1], CommandFailed)


def test_a_vehicle_repeating_in_progress_cannot_keep_a_command_pending_forever() -> None:
    """Issue 13 (suspected, confirmed): each IN_PROGRESS restarted the wait, so a vehicle that
    repeats it every second kept the command pending for ever. Now it ends at the bound
    (60 s after the first IN_PROGRESS by default)."""
    s = CommandSender(timeouts=CommandTimeouts(in_progress_timeout_s=2.0))
    s.send_long(1, 1, TAKEOFF, [], 0.0)
    now = 0.1
    while now < 300.0 and s.pending:
        s.handle_message(ack(TAKEOFF, m.MAV_RESULT_IN_PROGRESS, progress=50), now)
        s.handle_timer(now + 1.0)
        now += 1.0
    assert s.pending == frozenset() and now == pytest.approx(60.1)
    failed = s.poll_events()[-1]
    assert isinstance(failed, CommandFailed) and failed.result is None
    assert failed.reason == "still IN_PROGRESS after 60 s"


def test_the_in_progress_bound_is_the_callers() -> None:
    s = CommandSender(timeouts=CommandTimeouts(in_progress_timeout_s=5.0, max_in_progress_s=3.0))
    s.send_long(1, 1, TAKEOFF, [], 0.0)
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_IN_PROGRESS), 1.0)
    assert s.next_timer() == pytest.approx(4.0)  # the bound, sooner than the silence timeout
    s.handle_message(ack(TAKEOFF, m.MAV_RESULT_IN_PROGRESS), 3.0)
    assert s.next_timer() == pytest.approx(4.0)  # a repeat does not move it
    s.handle_timer(4.0)
    assert s.pending == frozenset() and s.poll_events()[-1].reason == "still IN_PROGRESS after 3 s"


def test_same_command_twice_is_refused_not_confused() -> None:
    s = CommandSender()
    assert s.send_long(1, 1, ARM, [1], 0.0)
    assert s.send_long(1, 1, ARM, [0], 0.1) == []
    [ev] = s.poll_events()
    assert isinstance(ev, CommandFailed) and "already in flight" in ev.reason


def test_broadcast_component_accepts_ack_from_any_component() -> None:
    s = CommandSender()
    s.send_long(1, 0, ARM, [1], 0.0)
    s.handle_message(ack(ARM, m.MAV_RESULT_ACCEPTED, compid=1), 0.1)
    assert isinstance(s.poll_events()[0], CommandAccepted)


@pytest.mark.parametrize("seed", range(5))
def test_lossy_link_delivers_or_times_out_with_real_frames(seed: int) -> None:
    """A vehicle that ACKs every COMMAND_LONG it gets, behind 40 % loss each way."""
    up, down = Link(*GCS_IDS, loss=0.4, seed=seed), Link(1, 1, loss=0.4, seed=seed + 100)
    s = CommandSender(timeouts=CommandTimeouts(ack_timeout_s=0.3, max_retries=8))
    now = 0.0
    up.send(s.send_long(1, 1, ARM, [1], now), now)
    confirmations = []
    while s.pending:
        now = min(t for t in (up.next_delivery(), down.next_delivery(), s.next_timer()) if t is not None)
        for cmd in up.deliver(now):
            confirmations.append(cmd.confirmation)
            down.send([m.MAVLink_command_ack_message(cmd.command, 0, 0, 0, *GCS_IDS)], now)
        for msg in down.deliver(now):
            s.handle_message(msg, now)
        if (t := s.next_timer()) is not None and t <= now:
            up.send(s.handle_timer(now), now)
    [ev] = [e for e in s.poll_events() if not isinstance(e, CommandInProgress)]
    if isinstance(ev, CommandAccepted):
        assert confirmations and ev.retries >= max(confirmations)
    else:
        assert ev.result is None
    assert confirmations == sorted(confirmations)
