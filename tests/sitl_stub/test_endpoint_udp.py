"""The stub over real UDP with pymavlink as the ground station: discovery, streams, commands, missions.

One six-vehicle stub (the paper's scenario) at speed 10 serves the module; each test
uses its own vehicles so the tests do not depend on one another's order. Rates are read
in simulated time (``time_boot_ms``), waits are sized from ``SPEED``.
"""
from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest
from pymavlink.generator.mavcrc import x25crc

from gcs.protocol.mission import MissionClear, MissionDownload, MissionUpload, UploadCompleted
from models.world.scenario import Scenario
from sitl_stub import Stub
from sitl_stub.server import start_positions
from tests.sitl_stub.helpers import M, Client, big_buffer, home_of, mission_through, stub_running, take_off

# x10, the demo's and the sweep's speed: the stub serving six ground stations in this process then needs
# ~60 % of the core it shares (GIL) with the test's client; at x20 it needed ~85 % and, on a loaded
# machine, skipped stream slots (GLOBAL_POSITION_INT at 5-7 Hz of its 10 in simulated time)
SPEED = 10.0
SC = Scenario()


@pytest.fixture(scope="module")
def stub() -> Iterator[Stub]:
    with stub_running(SC, speed=SPEED) as s:
        yield s


@pytest.fixture
def clients() -> Iterator[list[Client]]:
    made: list[Client] = []
    yield made
    for c in made:
        c.close()


def _client(stub: Stub, sysid: int, clients: list[Client]) -> Client:
    c = Client(stub.ports[sysid - 1])
    clients.append(c)
    assert c.connect() is not None, f"no heartbeat from vehicle {sysid}"
    return c


def test_all_six_vehicles_answer_by_sysid_as_ardupilot_copters(stub: Stub, clients: list[Client]) -> None:
    for sysid in range(1, 7):
        c = Client(stub.ports[sysid - 1])
        clients.append(c)
        hb = c.connect()
        assert hb is not None and hb.get_srcSystem() == sysid and hb.get_srcComponent() == 1
        assert (hb.type, hb.autopilot) == (M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.get_msgbuf()[0] == 0xFD  # a MAVLink 2 frame
    # each vehicle reports where it stands: its formation slot, on the ground
    want = start_positions(SC)
    for sysid, c in enumerate(clients, start=1):
        pos = c.wait("LOCAL_POSITION_NED")
        assert pos is not None and pos.get_srcSystem() == sysid
        assert np.allclose([pos.y, pos.x], want[sysid - 1], atol=0.01) and abs(pos.z) < 0.01


def _steady(c: Client, sim_s: float, period_s: float, tries: int = 3) -> list:
    """What ``c`` receives over ``sim_s`` simulated s, in a window where the stub was not stalled: no gap
    in GLOBAL_POSITION_INT's ``time_boot_ms`` over 5 of its periods (``period_s``) or a tenth of the
    window, whichever is longer (a stall shorter than that moves a rate by under the tests' 20 %). A stub
    stalled by its host skips the slots it missed (``telemetry.Streams.due``), so a stalled window reads
    as a low rate; such a window is measured again, and every window stalled fails."""
    for _ in range(tries):
        msgs = c.collect(sim_s / SPEED)
        t = [m.time_boot_ms for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
        gap_s = max((b - a for a, b in zip(t, t[1:])), default=math.inf) / 1000.0
        if len(t) >= 2 and gap_s <= max(5.0 * period_s, 0.1 * sim_s):
            return msgs
    raise AssertionError(f"the stub stalled in each of {tries} windows (last gap {gap_s:.2f} s)")


def test_streams_arrive_at_their_rates_in_simulated_time(stub: Stub, clients: list[Client]) -> None:
    c = _client(stub, 2, clients)
    msgs = _steady(c, 20.0, 0.1)
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    span_s = (gpi[-1].time_boot_ms - gpi[0].time_boot_ms) / 1000.0
    assert span_s > 12.0  # ~20 simulated s
    rates = {"GLOBAL_POSITION_INT": 10, "LOCAL_POSITION_NED": 10, "ATTITUDE": 4, "HEARTBEAT": 1, "SYS_STATUS": 1,
             "RADIO_STATUS": 1, "EXTENDED_SYS_STATE": 1, "MISSION_CURRENT": 1}
    for kind, hz in rates.items():
        n = sum(m.get_type() == kind for m in msgs)
        assert abs(n / span_s - hz) <= 0.2 * hz + 0.15, (kind, n, span_s)
    jam = [m for m in msgs if m.get_type() == "NAMED_VALUE_FLOAT"]
    jam_p = [m for m in jam if m.name == "JAM_P"]
    jam_n = [m for m in jam if m.name == "JAM_N"]
    assert abs(len(jam_p) / span_s - 2.0) <= 0.5 and jam_n and all(m.value == 100 for m in jam_n)
    assert all(0.0 <= m.value < 0.1 for m in jam_p)  # 140 m from the jammer P is under 1 %


def test_set_message_interval_changes_and_disables_a_stream(stub: Stub, clients: list[Client]) -> None:
    c = _client(stub, 3, clients)
    gpi_id, att_id = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE
    ack = c.command(3, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi_id, 500_000)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert c.command(3, M.MAV_CMD_SET_MESSAGE_INTERVAL, att_id, -1).result == M.MAV_RESULT_ACCEPTED
    _, iv = c.request(3, "MESSAGE_INTERVAL", M.MAV_CMD_GET_MESSAGE_INTERVAL, gpi_id,
                      cond=lambda m: m.message_id == gpi_id)
    assert iv is not None and iv.interval_us == 500_000
    c.collect(2.0 / SPEED)  # let what was queued at the old rates drain
    msgs = _steady(c, 15.0, 0.5)
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    gpi = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    span_s = (gpi[-1].time_boot_ms - gpi[0].time_boot_ms) / 1000.0
    assert abs(len(gpi) / span_s - 2.0) <= 0.5 and len(hb) >= 8
    assert not any(m.get_type() == "ATTITUDE" for m in msgs)
    assert c.command(3, M.MAV_CMD_SET_MESSAGE_INTERVAL, gpi_id, 0).result == M.MAV_RESULT_ACCEPTED
    msgs = c.collect(6.0 / SPEED)
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) >= 30  # back to 10 Hz


def test_version_requests_answer_with_distinct_uids_and_capabilities(stub: Stub, clients: list[Client]) -> None:
    uids = set()
    for sysid in (1, 6):
        c = _client(stub, sysid, clients)
        ack, ver = c.request(sysid, "AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert ver is not None and ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        uids.add(ver.uid)
        ack, again = c.request(sysid, "AUTOPILOT_VERSION", M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
        assert ack.result == M.MAV_RESULT_ACCEPTED and again is not None and again.uid == ver.uid
        ack, home = c.request(sysid, "HOME_POSITION", M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == M.MAV_RESULT_ACCEPTED and home is not None
        lat, lon = home_of(SC).to_global(*start_positions(SC)[sysid - 1])
        assert abs(home.latitude - lat * 1e7) <= 1 and abs(home.longitude - lon * 1e7) <= 1
    assert len(uids) == 2


def test_protocol_version_is_sent_as_a_valid_mavlink2_frame(stub: Stub) -> None:
    """pymavlink has no PROTOCOL_VERSION, so this reads the raw frame and checks its CRC."""
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        big_buffer(s)
        s.settimeout(0.2)
        s.sendto(M.MAVLink_command_long_message(4, 1, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0)
                 .pack(gcs), ("127.0.0.1", stub.ports[3]))
        end, frame = time.monotonic() + 5.0, None
        while time.monotonic() < end and frame is None:
            try:
                data = s.recv(2048)
            except TimeoutError:
                continue
            if data[0] == 0xFD and int.from_bytes(data[7:10], "little") == 300:
                frame = data
    finally:
        s.close()
    assert frame is not None
    crc = x25crc(frame[1:-2])
    crc.accumulate(bytes([217]))
    assert int.from_bytes(frame[-2:], "little") == crc.crc
    assert int.from_bytes(frame[10:12], "little") == 200  # version: MAVLink 2


def test_commands_arm_take_off_reposition_and_return(stub: Stub, clients: list[Client]) -> None:
    c = _client(stub, 4, clients)
    assert c.command(4, 31010, 1).result == M.MAV_RESULT_UNSUPPORTED  # MAV_CMD_USER_1
    assert c.command(4, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 20).result == M.MAV_RESULT_FAILED  # disarmed
    ack = None
    for attempt in range(4):  # resent as a GCS does (see the DO_REPOSITION below)
        c.mav.set_mode_send(4, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)  # the SET_MODE message: GUIDED
        ack = c.wait("COMMAND_ACK", 1.0, cond=lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE)
        if ack is not None:
            break
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    take_off(c, 4, alt_m=20.0)
    hb = c.wait("HEARTBEAT", cond=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb is not None and hb.custom_mode == 4
    assert c.wait("GLOBAL_POSITION_INT", 100.0 / SPEED, cond=lambda m: m.relative_alt > 19_000) is not None
    state = c.wait("EXTENDED_SYS_STATE")
    assert state.landed_state == M.MAV_LANDED_STATE_IN_AIR
    home = home_of(SC)
    x0, y0 = start_positions(SC)[3]
    lat, lon = home.to_global(x0 + 30.0, y0)
    ack = None
    for attempt in range(4):  # resent as a GCS does: the paper scenario's jammer costs ~0.5% of frames here
        c.mav.command_int_send(4, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                               -1, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 20.0)
        ack = c.wait("COMMAND_ACK", 1.0, cond=lambda m: m.command == M.MAV_CMD_DO_REPOSITION)
        if ack is not None:
            break
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    there = c.wait("LOCAL_POSITION_NED", 100.0 / SPEED, cond=lambda m: abs(m.y - (x0 + 30.0)) < 0.5 and abs(m.vy) < 0.1)
    assert there is not None
    assert c.command(4, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == M.MAV_RESULT_ACCEPTED
    disarmed = c.wait("HEARTBEAT", 160.0 / SPEED, cond=lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert disarmed is not None and disarmed.custom_mode == 6  # RTL lands at launch and disarms
    v = stub.truth()["vehicles"]["4"]
    assert abs(v["x"] - x0) < 2.0 and abs(v["y"] - y0) < 2.0 and v["alt_m"] == 0.0
    assert v["path_length_m"] > 55.0


def test_a_mission_is_uploaded_downloaded_identical_and_flown_to_completion(stub: Stub, clients: list[Client]) -> None:
    c = _client(stub, 5, clients)
    x0, y0 = start_positions(SC)[4]
    pts = [(x0 + 25.0, y0), (x0 + 25.0, y0 + 25.0), (x0, y0 + 25.0)]
    items = mission_through(home_of(SC), pts, alt_m=20.0)
    events = c.transfer(MissionUpload(5, 1, items))
    assert any(isinstance(e, UploadCompleted) for e in events), events
    down = MissionDownload(5, 1)
    c.transfer(down)
    assert down.done and tuple(down.received) == tuple(items)
    take_off(c, 5, alt_m=20.0)
    assert c.wait("GLOBAL_POSITION_INT", 100.0 / SPEED, cond=lambda m: m.relative_alt > 19_000) is not None
    assert c.command(5, M.MAV_CMD_MISSION_START, 0, 0).result == M.MAV_RESULT_ACCEPTED
    reached = []
    end = time.monotonic() + 160.0 / SPEED
    while time.monotonic() < end and 3 not in reached:
        m = c.wait("MISSION_ITEM_REACHED", 0.5)
        if m is not None:
            reached.append(m.seq)
    assert reached == [1, 2, 3]
    cur = c.wait("MISSION_CURRENT")
    assert cur.seq == 3 and cur.mission_state == M.MISSION_STATE_COMPLETE
    c.collect(5.0 / SPEED)  # it holds at the last waypoint
    truth = stub.truth()["vehicles"]["5"]
    assert truth["mission_done"] and truth["mode"] == "AUTO"
    assert np.hypot(truth["x"] - pts[-1][0], truth["y"] - pts[-1][1]) < 2.0 and abs(truth["alt_m"] - 20) < 1.0
    clear = MissionClear(5, 1)
    c.transfer(clear)
    assert clear.done
    empty = MissionDownload(5, 1)
    c.transfer(empty)
    assert empty.done and empty.received == []
