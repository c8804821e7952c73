"""The stub's pure parts without sockets: kinematics, jamming, stream schedule, mission flight, parsing."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.protocol.mission import DIALECT as M
from models.world.geo import Home
from models.world.jamming import Jammer, danger_radius
from sitl_stub.autopilot import AUTO, GUIDED, Autopilot
from sitl_stub.link import JammedLink
from sitl_stub.telemetry import STREAMS, StreamTable
from sitl_stub.vehicle import Vehicle
from sitl_stub.world import World
from tests.sitl_stub.helpers import mission_through

HOME = Home(36.3725, 127.3604, 0.0)


def _fly(world: World, seconds: float, dt: float = 0.05) -> list:
    events = []
    t = 0.0
    for _ in range(int(round(seconds / dt))):
        t += dt
        events.append(world.step(dt, t))
    return events


def test_speed_and_acceleration_are_bounded_and_the_vehicle_stops_on_its_goal() -> None:
    w = World(np.array([[0.0, 0.0]]), [], 0.5, speed_mps=5.0)
    w.powered[0] = True
    w.alt[0] = 10.0
    w.set_goal(0, 100.0, 0.0, 10.0, radius_m=1.0)
    speeds, arrived, dt, t = [], [], 0.05, 0.0
    prev = w.vel.copy()
    for k in range(800):
        t += dt
        ev = w.step(dt, t)
        speeds.append(float(np.linalg.norm(w.vel[0])))
        assert np.linalg.norm(w.vel[0] - prev[0]) <= w.accel_mps2 * dt + 1e-9
        prev = w.vel.copy()
        if ev.arrived.size:
            arrived.append(k)
    assert max(speeds) <= 5.0 + 1e-9 and max(speeds) > 4.9
    assert len(arrived) == 1  # reported once
    assert abs(w.pos[0, 0] - 100.0) < 0.05 and np.linalg.norm(w.vel[0]) < 1e-6


def test_a_vehicle_entering_the_danger_radius_is_stuck_there_for_good() -> None:
    jam = Jammer(60.0, 0.0, 0.966)
    r_tau = danger_radius(jam.A, 0.5)
    w = World(np.array([[0.0, 0.0], [0.0, 50.0]]), [jam], 0.5, speed_mps=5.0)
    w.powered[:] = True
    w.alt[:] = 10.0
    w.set_goal(0, 120.0, 0.0, 10.0)
    w.set_goal(1, 0.0, 80.0, 10.0)
    events = _fly(w, 30.0)
    jammed = [k for k, ev in enumerate(events) if 0 in ev.jammed]
    assert len(jammed) == 1 and bool(w.jammed[0]) and not w.jammed[1]
    stuck_at = w.pos[0].copy()
    assert 60.0 - r_tau <= stuck_at[0] < 60.0 - r_tau + 0.5  # stopped within one step of the edge
    assert abs(w.jammed_at[0] - (jammed[0] + 1) * 0.05) < 1e-9
    w.set_goal(0, 0.0, 0.0, 30.0)
    _fly(w, 10.0)
    assert np.array_equal(w.pos[0], stuck_at) and w.alt[0] == 10.0
    assert w.pos[1, 1] > 79.0  # the other one flew on


def test_stream_table_runs_each_stream_at_its_rate_and_honours_intervals() -> None:
    table = StreamTable(3)
    counts = np.zeros((3, len(STREAMS)))
    t = 0.0
    while t < 10.0:
        t += 0.01
        for i, c in table.due(t):
            counts[i, c] += 1
    rates = np.array([s.hz for s in STREAMS])
    assert np.all(np.abs(counts - rates * 10.0) <= 1.0)
    gpi = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
    assert table.set_interval(1, gpi, 500_000, t) and table.interval_us(1, gpi) == 500_000
    assert table.set_interval(2, gpi, -1, t) and table.interval_us(2, gpi) == -1
    assert not table.set_interval(0, 9999, 1000, t)
    counts[:] = 0
    start = t
    while t < start + 10.0:
        t += 0.01
        for i, c in table.due(t):
            counts[i, c] += 1
    col = [s.key for s in STREAMS].index("GLOBAL_POSITION_INT")
    assert abs(counts[0, col] - 100) <= 1 and abs(counts[1, col] - 20) <= 1 and counts[2, col] == 0
    table.set_interval(1, gpi, 0, t)
    assert table.interval_us(1, gpi) == 100_000


def test_stream_table_keeps_its_rate_when_turns_come_late_and_skips_a_long_stall() -> None:
    table = StreamTable(1)
    col = [s.key for s in STREAMS].index("GLOBAL_POSITION_INT")
    rng = np.random.default_rng(3)
    t, n = 0.0, 0
    while t < 10.0:  # a busy loop: every turn up to 9 ms late for a 10 Hz stream (100 ms)
        t += 0.004 + rng.random() * 0.009
        n += sum(c == col for _, c in table.due(t))
    assert abs(n - 100) <= 1
    t += 2.0  # a 2 s stall: one message, not twenty
    assert sum(c == col for _, c in table.due(t)) == 1
    assert sum(c == col for _, c in table.due(t + 0.001)) == 0


def test_autopilot_flies_a_mission_in_auto_and_reports_each_item() -> None:
    w = World(np.array([[0.0, 0.0]]), [], 0.5, speed_mps=5.0)
    ap = Autopilot(w, 0, HOME, flight_alt_m=20.0)
    items = tuple(mission_through(HOME, [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0)], alt_m=15.0))
    ap.load_mission(items, 0.0)
    assert not ap.start_mission(0.0, None)  # disarmed: refused
    assert ap.set_mode(GUIDED, 0.0) and ap.arm(0.0) and ap.takeoff(15.0)
    t = 0.0
    for _ in range(800):
        t += 0.05
        ev = w.step(0.05, t)
        for _i in ev.arrived.tolist():
            ap.on_arrived(t)
        if ap.airborne and w.alt[0] >= 14.5 and ap.mode != AUTO:
            assert ap.start_mission(t, None)
    reached = [m.seq for m in ap.outbox if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [1, 2, 3] and ap.mission_done
    assert np.linalg.norm(w.pos[0] - [0.0, 20.0]) < 2.0 and abs(w.alt[0] - 15.0) < 1.0
    last = [m for m in ap.outbox if m.get_type() == "MISSION_CURRENT"][-1]
    assert last.seq == 3 and last.mission_state == M.MISSION_STATE_COMPLETE


def _vehicle() -> Vehicle:
    w = World(np.array([[0.0, 0.0]]), [], 0.5, speed_mps=5.0)
    return Vehicle(0, w, HOME, StreamTable(1), JammedLink(7, 1), 20.0)


@settings(max_examples=200, deadline=None)
@given(junk=st.binary(max_size=300))
def test_parse_never_raises_and_finds_a_valid_frame_after_garbage(junk: bytes) -> None:
    v = _vehicle()
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client)
    assert isinstance(v.parse(junk), list)  # garbage alone: whatever, but no exception
    # a frame right after junk that ends cleanly (no partial header) is still found
    msgs = v.parse(junk.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00") + frame)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]


def test_a_frame_with_a_bad_crc_is_not_a_frame() -> None:
    v = _vehicle()
    client = M.MAVLink(None, srcSystem=255, srcComponent=190)
    frame = bytearray(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client))
    frame[-1] ^= 0xFF
    assert v.parse(bytes(frame)) == [] and v.rx_invalid == 1


def test_random_datagrams_are_almost_never_taken_for_frames() -> None:
    """Only a CRC-valid frame of a known message counts (pymavlink alone accepts unknown ids unchecked)."""
    v = _vehicle()
    rng = np.random.default_rng(3)
    accepted = sum(bool(v.parse(rng.bytes(1400))) for _ in range(600))
    assert accepted <= 2


def test_a_resent_command_is_answered_with_its_first_result_not_run_twice() -> None:
    v = _vehicle()
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)

    def send(cmd: int, confirmation: int, *p: float) -> int:
        params = list(p) + [0.0] * (7 - len(p))
        frame = M.MAVLink_command_long_message(1, 1, cmd, confirmation, *params).pack(gcs)
        (msg,) = v.parse(frame)
        (ack,) = [m for m in v.handle(msg, 1.0, 0.0) if m.get_type() == "COMMAND_ACK"]
        return ack.result

    assert send(M.MAV_CMD_DO_SET_MODE, 0, 1, 4) == M.MAV_RESULT_ACCEPTED
    assert send(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1) == M.MAV_RESULT_ACCEPTED
    assert send(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_ACCEPTED
    v.world.step(0.5, 1.5)  # off the ground now
    assert send(M.MAV_CMD_NAV_TAKEOFF, 1, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_ACCEPTED  # the retry
    assert send(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10) == M.MAV_RESULT_FAILED  # a new one: flying already
