"""Issue 19 item 3 against the station (``gcs.fleet.station``) with a fake clock: a vehicle
whose link starts losing frames, with no estimate to plan around, slows the whole swarm
(DO_CHANGE_SPEED to every vehicle in the air, an alert saying why), and the slow-down ends
with its reason once the loss falls back. The loss is real: MAVLink frames with sequence
gaps, as a jammed link delivers them; the controller ticks on the station's own views."""
from __future__ import annotations

from typing import Any

import numpy as np

from gcs.app.assembly import make_station
from gcs.app.config import parse_config
from gcs.fleet.autopilot import ARDUCOPTER
from gcs.fleet.station import Station
from gcs.fleet.vehicle import Vehicle
from gcs.protocol.mission import waypoint
from gcs.protocol.mission_types import DIALECT as M
from tests.fleet.helpers import Radio, heartbeat, position

AUTO = ARDUCOPTER.auto


def _station() -> tuple[Station, dict[int, Radio]]:
    st = make_station(parse_config({"endpoints": [{"url": "udpout:127.0.0.1:9"}]}, env={}))
    st.started = True
    radios = {}
    for sysid in (1, 2):
        v = st.swarm.vehicles[sysid] = Vehicle(sysid, st.home)
        radios[sysid] = Radio(sysid)
        v.handle(radios[sysid].frame(heartbeat(AUTO, armed=True)), "link", 0.0)
        st.flight.add(sysid, 0.0)
        st.flight.seqs[sysid].phase = "ready"
        st.uploader.adopt(sysid, [waypoint(0, st.home.lat, st.home.lon, 0.0)], 1)
        st.controller.adopt({sysid: ((300.0, 10.0 * sysid), np.array([[300.0, 10.0 * sysid]]))})
    return st, radios


def _speeds(out: list[tuple[int, Any]]) -> dict[int, float]:
    return {s: m.param2 for s, m in out if m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_CHANGE_SPEED}


def _fly(st: Station, radios: dict[int, Radio], t0: float, seconds: float, lose: dict[int, int]) -> list[Any]:
    """10 Hz position frames (every ``lose[sysid]``-th lost), a tick every 0.5 s; the ticks' decisions
    and what the station sent, as (t, decision, sent)."""
    ticks = []
    lat, lon = st.home.lat, st.home.lon
    for i in range(int(seconds * 10)):
        t = t0 + i / 10
        for sysid, r in radios.items():
            if lose.get(sysid) and i % lose[sysid] == 0:
                r.skip()
                continue
            st.swarm.vehicles[sysid].handle(r.frame(position(t, lat, lon + 1e-5 * t, vn=0.0, ve=5.0)), "link", t)
        if i % 5 == 4:
            d = st.controller.tick(t, st.swarm.snapshot(), st.views(), False, speed_mps=5.0, cycle_s=1.5)
            ticks.append((t, d, st.apply(t, t, d)))
    return ticks


def test_rising_loss_with_no_estimate_slows_the_swarm_and_the_slow_down_ends_with_its_reason() -> None:
    st, radios = _station()
    quiet = _fly(st, radios, 0.0, 8.0, {})
    assert not any(_speeds(sent) for _, _, sent in quiet)  # no loss: nobody slowed
    rise = _fly(st, radios, 8.0, 3.0, {1: 3})  # vehicle 1 loses a third of its frames
    slowed = [(t, d, sent) for t, d, sent in rise if _speeds(sent)]
    assert slowed, "a rising loss slowed nobody"
    t_slow, d, sent = slowed[0]
    assert _speeds(sent) == {1: 2.2, 2: 2.2}  # the whole swarm, at the caution speed
    assert t_slow - 8.0 <= 2.0  # within two seconds of the first lost frame
    assert any("caution: loss rising on vehicle(s) [1]" in a and "no informative estimate" in a for a in d.alerts)
    assert st.speeds.target_mps == 2.2
    calm = _fly(st, radios, 11.0, 4.0, {})
    ended = [(d, sent) for _, d, sent in calm if _speeds(sent)]
    assert len(ended) == 1 and _speeds(ended[0][1]) == {1: 5.0, 2: 5.0}
    assert any("caution ended: loss below 5% on every vehicle" in a for a in ended[0][0].alerts)
    assert st.speeds.target_mps == 5.0
