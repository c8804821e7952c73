"""The .tlog: real MAVLink frames in, pymavlink's own tlog reader replays every one of them."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from gcs.edge.tlog import TlogSink, split_frames
from gcs.view.track import read_tlog
from models.world.geo import Home
from models.estimator.snapshot import Estimate, JammerEstimate

HOME = Home(36.3725, 127.3604)


def _position_frame(mav: mavlink2.MAVLink, t_s: float, x: float, y: float) -> bytes:
    lat, lon = HOME.to_global(x, y)
    msg = mav.global_position_int_encode(int(t_s * 1000), int(round(lat * 1e7)), int(round(lon * 1e7)), 30000, 30000, 500, 0, 0, 9000)
    return bytes(msg.pack(mav))


def _write_run(path: Path, vehicles: int = 6, steps: int = 40) -> dict[int, list[tuple[float, float, float]]]:
    mavs = {s: mavlink2.MAVLink(None, srcSystem=s, srcComponent=1) for s in range(1, vehicles + 1)}
    sent: dict[int, list[tuple[float, float, float]]] = {s: [] for s in mavs}
    wall0 = time.time()
    with TlogSink(path, flush_s=0.05) as sink:
        for k in range(steps):
            t = 0.5 * k
            for s, mav in mavs.items():
                x, y = 5.0 * t, 8.0 * s
                sink.on_mavlink(_position_frame(mav, t, x, y), wall0 + t, outgoing=False)
                sent[s].append((t, x, y))
                hb = mav.heartbeat_encode(2, 12, 1, 0, 4)
                sink.on_mavlink(bytes(hb.pack(mav)), wall0 + t, outgoing=False)
            jam = JammerEstimate(150.0 - k, 4.0, 0.966, 20.0, np.eye(2) * (100.0 / (k + 1)), 2.0)
            sink.on_estimate(t, Estimate([jam], informative=k > 0))
    return sent


def test_every_frame_written_is_replayed_by_mavutil(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    sent = _write_run(path)
    conn = mavutil.mavlink_connection(str(path))
    seen: dict[int, list[tuple[float, float, float]]] = {}
    stamps = []
    while (msg := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        x, y = HOME.to_local(msg.lat / 1e7, msg.lon / 1e7)
        seen.setdefault(msg.get_srcSystem(), []).append((msg.time_boot_ms / 1000.0, x, y))
        stamps.append(msg._timestamp)
    conn.close()
    assert sorted(seen) == sorted(sent)
    for s in sent:
        assert len(seen[s]) == len(sent[s])
        assert np.allclose(np.array(seen[s]), np.array(sent[s]), atol=0.02)
    # the 8-byte timestamps are the wall times given, to the microsecond
    assert abs((stamps[-1] - stamps[0]) - 19.5) < 1e-3


def test_heartbeats_and_estimates_are_in_the_log_too(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    _write_run(path, vehicles=2, steps=10)
    conn = mavutil.mavlink_connection(str(path))
    counts: dict[str, int] = {}
    while (msg := conn.recv_match()) is not None:
        counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    conn.close()
    assert counts["HEARTBEAT"] == 20 and counts["GLOBAL_POSITION_INT"] == 20
    assert counts["NAMED_VALUE_INT"] == 20 and counts["DEBUG_VECT"] == 20  # EST_N+EST_INF, EST0+EST0S


def test_estimates_are_recovered_from_the_log(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    _write_run(path, vehicles=3, steps=20)
    track = read_tlog(path, HOME)
    assert sorted(track.positions) == [1, 2, 3] and len(track.estimates) == 20
    t, est = track.estimates[4]
    assert t == 2.0 and est.informative
    j = est.jammers[0]
    assert (j.x, j.y, j.r_tau_m) == (146.0, 4.0, 20.0)
    assert abs(j.pos_std_m - np.sqrt(20.0)) < 1e-4 and abs(j.A - 0.966) < 1e-6
    assert track.estimates[0][1].informative is False
    assert np.allclose(track.positions_at(2.2)[2], (10.0, 16.0), atol=0.02)


def test_datagrams_with_several_frames_get_one_record_each(tmp_path: Path) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    a = bytes(mav.heartbeat_encode(2, 12, 1, 0, 4).pack(mav))
    b = _position_frame(mav, 1.0, 3.0, 4.0)
    assert split_frames(a + b) == [a, b]
    with TlogSink(tmp_path / "x.tlog") as sink:
        sink.on_mavlink(a + b, time.time(), outgoing=False)
    conn = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    types = []
    while (msg := conn.recv_match()) is not None:
        types.append(msg.get_type())
    assert types == ["HEARTBEAT", "GLOBAL_POSITION_INT"]


def test_logging_does_not_block_the_caller(tmp_path: Path) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    frame = _position_frame(mav, 1.0, 3.0, 4.0)
    with TlogSink(tmp_path / "x.tlog", flush_s=0.2, max_pending=5000) as sink:
        t0 = time.perf_counter()
        for _ in range(20_000):
            sink.on_mavlink(frame, time.time(), outgoing=True)
        per_call_us = (time.perf_counter() - t0) / 20_000 * 1e6
    assert per_call_us < 50, per_call_us
    assert sink.frames_written + sink.dropped == 20_000


def _stamps(path: Path, kind: str = "GLOBAL_POSITION_INT") -> list[float]:
    conn = mavutil.mavlink_connection(str(path))
    out = []
    while (msg := conn.recv_match(type=kind)) is not None:
        out.append(msg._timestamp)
    conn.close()
    return out


def test_stamps_run_in_vehicle_time_so_a_replay_runs_at_flight_speed(tmp_path: Path) -> None:
    """A stub at --speed 10: 20 vehicle seconds arrive in 2 wall seconds; the log spans 20 s."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    wall0 = time.time()
    with TlogSink(tmp_path / "run.tlog", flush_s=0.05) as sink:
        sink.on_mavlink(bytes(mav.heartbeat_encode(2, 12, 1, 0, 4).pack(mav)), wall0, outgoing=False)
        for k in range(41):
            t = 9.858 + 0.5 * k  # the vehicle booted before the GCS heard it
            sink.on_mavlink(_position_frame(mav, t, 0.0, 0.0), wall0 + 0.05 * k, outgoing=False)
    stamps = _stamps(tmp_path / "run.tlog")
    assert abs(stamps[0] - wall0) < 1e-3  # the log starts at the wall time of its first frame
    assert abs((stamps[-1] - stamps[0]) - 20.0) < 1e-3


def test_one_far_future_frame_does_not_push_the_stamps_ahead(tmp_path: Path) -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    wall0 = time.time()
    with TlogSink(tmp_path / "run.tlog", flush_s=0.05) as sink:
        for k in range(10):
            t = 4e6 if k == 5 else float(k)
            sink.on_mavlink(_position_frame(mav, t, 0.0, 0.0), wall0 + k, outgoing=False)
    stamps = _stamps(tmp_path / "run.tlog")
    assert max(stamps) - stamps[0] < 10.0


def test_a_restarted_gcs_keeps_the_old_log(tmp_path: Path) -> None:
    """Issue 13 item 15: the second start used to truncate the first one's log ("wb")."""
    path = tmp_path / "gcs.tlog"
    _write_run(path, vehicles=1, steps=5)
    first = path.read_bytes()
    _write_run(path, vehicles=1, steps=3)
    assert (tmp_path / "gcs.1.tlog").read_bytes() == first
    _write_run(path, vehicles=1, steps=2)
    assert (tmp_path / "gcs.2.tlog").exists() and len(_stamps(path)) == 2


def test_a_missing_folder_is_an_error_not_made(tmp_path: Path) -> None:
    """Issue 13 item 13: TlogSink used to create any missing parents, even /nonexistent/dir."""
    import pytest

    from gcs.edge.tlog import TlogError

    with pytest.raises(TlogError, match="does not exist"):
        TlogSink(tmp_path / "nope" / "deeper" / "run.tlog")
    assert not (tmp_path / "nope").exists()
