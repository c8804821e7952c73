"""Swarm parts: other GCS parts' vehicles from zenoh telemetry (gcs.edge.peers) and a
controller of one part waiting for the rest (the formation rule every part applies alike,
``gcs.control.slots.part_goals``, is tested in tests/control/test_slots.py)."""
from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
import zenoh

from gcs.control.controller import ControlParams, Controller, VehicleView
from gcs.edge.fanout import session_config
from gcs.edge.payloads import telemetry_from
from gcs.edge.peers import PeerTable, PeerVehicles, merge_snapshot
from gcs.edge.sink import VehicleReport
from models.estimator.snapshot import Snapshot

KEY = "antijam/s/vehicle/{}/telemetry"


def _telemetry(sysid: int, x: float = 1.0, y: float = 2.0, p: float = 0.1, link: str = "ok") -> bytes:
    r = VehicleReport(sysid=sysid, t=5.0, x=x, y=y, alt_m=30.0, lat=36.0, lon=127.0, vx=1.0, vy=0.0, p=p,
                      dpdt=0.01, p_source="reported", link=link, mode="AUTO", armed=True, mission_seq=1,
                      mission_count=3)
    return telemetry_from(r).to_json()


def test_table_keeps_other_parts_fresh_vehicles() -> None:
    t = PeerTable(max_age_s=3.0)
    assert t.offer(KEY.format(4), _telemetry(4, x=10.0), now=100.0)
    assert t.offer(KEY.format(2), _telemetry(2), now=100.0)
    assert t.offer(KEY.format(5), _telemetry(5, link="lost"), now=100.0)
    rows = t.rows(now=100.5, own={2})
    assert rows.sysids == (4,)  # own vehicle 2 and lost vehicle 5 left out
    assert rows.positions.tolist() == [[10.0, 2.0]] and rows.p.tolist() == [0.1]
    assert rows.points() == [(4, 10.0, 2.0)]
    # age is wall time since receipt in vehicle seconds: 0.5 wall s at x10 is 5 s, too old...
    assert t.rows(now=101.5, own={2}, clock_rate=10.0).n == 0
    # ...but a row is kept for MIN_AGE_WALL_S of wall time at least: the fan-out publishes
    # at 5 Hz of wall time, so at x20 (3 vehicle s = 0.15 s) every row would be stale
    assert t.rows(now=100.5, own={2}, clock_rate=10.0).sysids == (4,)
    assert t.rows(now=100.9, own={2}, clock_rate=20.0).sysids == (4,)
    assert t.rows(now=103.5, own=set()).n == 0


@pytest.mark.parametrize("key, data", [
    (KEY.format(4), b"not json"),
    (KEY.format(4), b'{"schema": "antijam/status/1", "t": 1}'),
    (KEY.format(4), _telemetry(3)),  # the sysid in the key and in the payload disagree
    ("antijam/s/vehicle/x/telemetry", _telemetry(4)),
    (KEY.format(4), _telemetry(4).replace(b'"p":0.1', b'"p":7')),
])
def test_bad_payloads_are_counted_never_stored(key: str, data: bytes) -> None:
    t = PeerTable()
    assert not t.offer(key, data, now=0.0)
    assert t.bad_payloads == 1 and t.rows(0.0, set()).n == 0


def test_merged_snapshot_has_every_part_measurement() -> None:
    own = Snapshot(np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.array([0.2]), np.zeros(1), t=7.0, window_packets=20)
    t = PeerTable()
    t.offer(KEY.format(4), _telemetry(4, x=5.0, p=0.3), now=0.0)
    snap = merge_snapshot(own, t.rows(0.0, {1}))
    assert snap.n == 2 and snap.positions.tolist() == [[0.0, 0.0], [5.0, 2.0]]
    assert snap.p.tolist() == [0.2, 0.3] and snap.t == 7.0 and snap.window_packets == 20


def test_merged_snapshot_keeps_who_reports_jam_p_and_this_parts_radio_readings() -> None:
    """Dropped, a two-part swarm's estimator saw no JAM_P and no radio: it took every P for link loss
    after its blind time and flew the blind cruise (``CombinedEstimator.sensing``)."""
    from models.estimator.interference import CombinedEstimator, InterferenceEstimator
    from models.estimator.tracker import Tracker

    own = Snapshot(np.array([[0.0, 0.0], [10.0, 0.0]]), np.zeros((2, 2)), np.array([0.2, 0.1]), np.zeros(2), t=7.0,
                   window_packets=20, rssi_dbm=np.array([-70.0, -71.0]), noise_dbm=np.array([-100.0, np.nan]),
                   radio_t=np.array([6.5, np.nan]), p_reported=np.array([False, False]))
    t = PeerTable()
    t.offer(KEY.format(4), _telemetry(4, x=5.0, p=0.3), now=0.0)  # p_source "reported": JAM_P
    snap = merge_snapshot(own, t.rows(0.0, {1, 2}))
    assert snap.n == 3 and snap.p_reported.tolist() == [False, False, True]
    assert snap.noise_dbm[0] == -100.0 and np.isnan(snap.noise_dbm[1:]).all()
    assert snap.rssi_dbm[:2].tolist() == [-70.0, -71.0] and np.isnan(snap.rssi_dbm[2])
    assert snap.radio_t[0] == 6.5 and np.isnan(snap.radio_t[1:]).all()
    est = CombinedEstimator(Tracker(use_gcn=False), InterferenceEstimator())
    for k in range(12):  # past the blind time: the other part's vehicle reports JAM_P
        est.update(merge_snapshot(Snapshot(own.positions, own.velocities, own.p, own.dpdt, t=7.0 + k,
                                           window_packets=20, p_reported=np.array([False, False])),
                                  t.rows(0.0, {1, 2})))
    assert est.sensing(snap) == "jam-p"
    bare = Snapshot(own.positions, own.velocities, own.p, own.dpdt, t=7.0)  # no radio, nobody says
    merged = merge_snapshot(bare, t.rows(0.0, {1, 2}))
    assert merged.rssi_dbm is None and merged.noise_dbm is None and merged.p_reported.tolist() == [False, False, True]


def test_controller_of_one_part_waits_for_the_rest_of_the_swarm() -> None:
    c = Controller(ControlParams(target=(300.0, 0.0), swarm_size=6), estimator=None)
    own = [VehicleView(s, 0.0, 10.0 * s, ready=True) for s in (1, 2, 3)]
    waiting = c.tick(1.0, None, own, start=True)
    assert waiting.uploads == [] and waiting.alerts == ["waiting for the rest of the swarm: 3 of 6 vehicles heard"]
    remote = [(s, 0.0, 10.0 * s) for s in (4, 5, 6)]
    d = c.tick(1.5, None, own, start=True, remote=remote)
    assert sorted(r.sysid for r in d.uploads) == [1, 2, 3]
    assert sorted(c.goals) == [1, 2, 3]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_peer_vehicles_over_a_real_zenoh_session() -> None:
    port = _free_port()
    ep = f"tcp/127.0.0.1:{port}"
    with zenoh.open(session_config(listen=ep)) as ours, zenoh.open(session_config(listen=None, connect=ep)) as theirs:
        peers = PeerVehicles(ours, "s", lambda: {1})
        pub = theirs.declare_publisher(KEY.format(4))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and peers.snapshot_rows().n == 0:
            pub.put(_telemetry(4))
            theirs.put(KEY.format(1), _telemetry(1))  # our own vehicle, published elsewhere: ignored
            theirs.put(KEY.format(6), b"junk")
            time.sleep(0.05)
        rows = peers.snapshot_rows()
        peers.close()
    assert rows.sysids == (4,)
    assert peers.bad_payloads >= 1


# ---- issue 13, item 6: no NaN or infinity past the payload boundary ----------------------

@pytest.mark.parametrize("field, bad", [
    ("x", b"NaN"), ("y", b"Infinity"), ("vx", b"-Infinity"), ("dpdt", b"NaN"), ("x", b"1e400"),
    ("t", b"NaN"), ("alt_m", b"1e300"), ("vy", b"1e9"), ("x", b"3e7"),
])
def test_non_finite_or_absurd_peer_telemetry_is_refused(field: str, bad: bytes) -> None:
    doc = json.loads(_telemetry(4))
    raw = json.dumps(doc).replace(f'"{field}": {json.dumps(doc[field])}'.encode().decode(), f'"{field}": {bad.decode()}')
    assert bad.decode() in raw
    t = PeerTable()
    assert not t.offer(KEY.format(4), raw.encode(), now=0.0)
    assert t.bad_payloads == 1 and t.rows(0.0, set()).n == 0


def test_a_non_finite_row_that_got_in_is_left_out_of_the_tracker_input() -> None:
    from gcs.edge.payloads import Telemetry
    t = PeerTable()
    t.offer(KEY.format(4), _telemetry(4, x=5.0), now=0.0)
    good = t._latest[4][0]
    t._latest[6] = (Telemetry.model_construct(**{**dict(good), "sysid": 6, "x": float("nan")}), 0.0)
    rows = t.rows(0.0, set())
    assert rows.sysids == (4,) and np.isfinite(rows.positions).all()
