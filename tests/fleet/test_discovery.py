"""Issue 13, item 9: with ``vehicles`` unset, one sysid heartbeating "armed" with no position
kept the first plan waiting forever. Discovery has a deadline (``SETTLE_DEADLINE_X``
discovery times): then the vehicles that settled are planned, the others alerted."""
from __future__ import annotations

from gcs.app.assembly import make_station
from gcs.fleet.station import SETTLE_DEADLINE_X
from tests.app.test_hold import _config
from tests.fleet.helpers import Radio, heartbeat, position


def test_a_vehicle_that_never_settles_is_left_out_after_the_deadline() -> None:
    st = make_station(_config(discovery_s=2.0))
    for sysid in (1, 2):
        st.handle_frame("a", Radio(sysid).frame(heartbeat(0, armed=True)), 0.1 * sysid)
    st.handle_frame("a", Radio(1).frame(position(50.0, *st.home.to_global(5.0, 0.0), 30.0)), 0.3)
    assert st.flight.ready(1) and not st.flight.ready(2)  # 2: armed, never a position
    assert st.tick_input(50.0, 3.0)[1] is False  # discovery over, 2 still unsettled: wait
    deadline = 0.1 + SETTLE_DEADLINE_X * 2.0
    assert st.tick_input(50.0, deadline - 0.5)[1] is False
    views, start, _ = st.tick_input(50.0, deadline + 0.1)
    assert start and [v.sysid for v in views if v.ready] == [1]
    assert any("vehicle 2 did not settle" in a for a in st.alerts()), st.alerts()


def test_a_swarm_whose_vehicles_never_all_come_up_is_alerted_not_silent() -> None:
    # issue 18: the demo sets ``vehicles``; with one of them never up, no plan was ever made
    # and nothing said (missions=0, no alert): the first plan still waits, but says so
    st = make_station(_config(discovery_s=2.0, vehicles=2))
    for sysid in (1, 2):
        st.handle_frame("a", Radio(sysid).frame(heartbeat(0, armed=True)), 0.1 * sysid)
    st.handle_frame("a", Radio(1).frame(position(50.0, *st.home.to_global(5.0, 0.0), 30.0)), 0.3)
    deadline = 0.1 + SETTLE_DEADLINE_X * 2.0
    assert st.tick_input(50.0, deadline - 0.5)[1] is False
    assert not any("no plan yet" in a for a in st.alerts()), st.alerts()
    assert st.tick_input(50.0, deadline + 0.1)[1] is False
    waiting = [a for a in st.alerts() if a.startswith("no plan yet")]
    assert waiting == ["no plan yet: 1 of 2 vehicles up 20 s after the first was heard (2 heard); the first plan waits for all 2"]
