"""Mission items as messages and as QGC WPL 110 text (read by pymavlink's own loader too)."""
from __future__ import annotations

import math

import pytest
from pymavlink import mavwp

from gcs.protocol.mission import DIALECT, MissionItem, WplError, dump_wpl, load_wpl, waypoint

m = DIALECT

MAVPROXY_STYLE = """QGC WPL 110
# a comment line, which pymavlink's loader skips too
0\t1\t0\t16\t0\t0\t0\t0\t36.372500\t127.360400\t30.000000\t1
1\t0\t3\t16\t5.00000000\t2.00000000\t0.00000000\t0.00000000\t36.37260000\t127.36060000\t31.500000\t1
2 0 2 178 1 8 -1 0 0 0 0 1
"""


def test_waypoint_fields_and_units() -> None:
    wp = waypoint(3, 36.3725, 127.3604, 30.0, hold_s=2.0, accept_radius_m=1.5)
    assert (wp.seq, wp.command, wp.frame) == (3, m.MAV_CMD_NAV_WAYPOINT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    assert (wp.x, wp.y, wp.z) == (363725000, 1273604000, 30.0)
    assert (wp.param1, wp.param2, wp.autocontinue) == (2.0, 1.5, 1)
    assert wp.lat == pytest.approx(36.3725) and wp.lon == pytest.approx(127.3604)


def test_item_message_round_trip_keeps_every_field() -> None:
    it = MissionItem(7, 3, 16, 1, 0, 1.0, 2.0, 3.0, 4.0, -123456789, 987654321, 12.5, 0)
    msg = it.to_msg(4, 1)
    assert msg.get_type() == "MISSION_ITEM_INT" and (msg.target_system, msg.target_component) == (4, 1)
    mav = m.MAVLink(None, srcSystem=255, srcComponent=190)
    decoded = m.MAVLink(None).parse_buffer(msg.pack(mav))[0]
    assert MissionItem.from_msg(decoded) == it


def test_legacy_item_scales_by_frame() -> None:
    glob = MissionItem(0, 3, 16, 0, 1, 0, 0, 0, 0, 363725000, 1273604000, 30.0)
    local = MissionItem(0, 1, 16, 0, 1, 0, 0, 0, 0, 123456, -20000, 5.0)  # LOCAL_NED: m * 1e4
    speed = MissionItem(0, 2, 178, 0, 1, 1, 8, -1, 0, 3, 0, 0.0)  # MAV_FRAME_MISSION: unscaled
    assert glob.to_legacy_msg(1, 1).x == pytest.approx(36.3725)
    assert local.to_legacy_msg(1, 1).x == pytest.approx(12.3456)
    assert speed.to_legacy_msg(1, 1).x == 3
    for it in (local, speed):
        assert MissionItem.from_msg(it.to_legacy_msg(1, 1)) == it


def test_load_wpl_reads_mavproxy_style_text() -> None:
    items = load_wpl(MAVPROXY_STYLE)
    assert [it.seq for it in items] == [0, 1, 2]
    assert items[0].current == 1 and items[0].x == 363725000 and items[0].y == 1273604000
    assert items[1].param1 == 5.0 and items[1].z == 31.5 and items[1].frame == 3
    assert items[2].command == 178 and items[2].x == 0


def test_dump_then_load_is_exact() -> None:
    items = [waypoint(i, 36.3725 + i * 1.234567e-5, 127.3604 - i * 7.654321e-5, 30 + i) for i in range(5)]
    assert load_wpl(dump_wpl(items)) == items


def test_pymavlink_loader_reads_our_dump(tmp_path) -> None:
    items = [waypoint(i, 36.3725 + i * 1e-4, 127.3604, 30.0 + i) for i in range(3)]
    path = tmp_path / "mission.waypoints"
    path.write_text(dump_wpl(items))
    loader = mavwp.MAVWPLoader()
    assert loader.load(str(path)) == 3
    for i, it in enumerate(items):
        wp = loader.wp(i)
        assert (wp.seq, wp.frame, wp.command) == (it.seq, it.frame, it.command)
        assert math.isclose(wp.x, it.lat, abs_tol=1e-7) and math.isclose(wp.z, it.z)


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("", "line 1"),
        ("QGC WPL 120\n", "line 1"),
        ("QGC WPL 110\n0 1 0 16 0 0 0 0 1 2\n", "line 2: expected 12 fields"),
        ("QGC WPL 110\n0 1 0 16 0 0 0 0 x 2 3 1\n", "line 2"),
        ("QGC WPL 110\n0 1 0 16 0 0 0 0 nan 2 3 1\n", "line 2: coordinates"),
        ("QGC WPL 110\n1 1 0 16 0 0 0 0 1 2 3 1\n", "item 0"),
    ],
)
def test_load_wpl_names_the_bad_line(text: str, where: str) -> None:
    with pytest.raises(WplError, match=where):
        load_wpl(text)
