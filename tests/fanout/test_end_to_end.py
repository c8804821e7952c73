"""The real GCS flying the stub, with the fan-out and the .tlog attached.

One short flight of the paper scenario (``gcs.run.fly``: the stub as its own process
over real UDP, the GCS in this one) with a ``ZenohSink`` and a ``TlogSink``, while a
separate ``antijam watch --json`` process listens over real zenoh. Then: telemetry of
all six vehicles arrived at about the configured rate, estimates arrived, everything
validated; the run.tlog opens with mavutil and replays every vehicle's positions,
which match the stub's ground truth; ``snapshots.png`` is drawn from it.
"""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from pymavlink import mavutil

from gcs.fanout import Keys, ZenohSink
from gcs.payloads import parse_payload
from gcs.tlog import TlogSink
from models.geo import Home
from models.scenario import Scenario, parse_scenario
from tests.fanout.helpers import WatchProcess, free_endpoint

SPEED = 5.0
TELEMETRY_HZ = 4.0


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from gcs import figures
    from gcs.run import fly

    out = tmp_path_factory.mktemp("demo")
    scenario = parse_scenario({**Scenario().model_dump(), "duration_s": 30.0})
    ep = free_endpoint()
    zsink = ZenohSink(listen=ep, telemetry_hz=TELEMETRY_HZ, estimate_hz=2.0, status_hz=1.0)
    watch = WatchProcess(ep)
    try:
        assert watch.wait_for(lambda ls: any(l["key"].endswith("alive/gcs") for l in ls), 30)
        result = fly(scenario, out, SPEED, sinks=[TlogSink(out / "run.tlog"), zsink], progress=None)
        lines = watch.wait_for(lambda ls: False, 0.5)
    finally:
        zsink.close()
        err = watch.stop()
    snapshots = figures.snapshots_png(out)
    return {"out": out, "scenario": scenario, "lines": lines, "err": err, "report": result.report,
            "snapshots": snapshots, "bad": watch.bad}


def test_a_subscriber_process_gets_all_six_vehicles_at_the_configured_rate(flown: dict) -> None:
    keys = Keys()
    subs = [l for l in flown["lines"] if l["via"] == "sub"]
    assert not flown["bad"] and "antijam watch:" not in flown["err"], flown["err"]
    for l in subs:  # the watch validated them; validate again here
        parse_payload(l["key"], json.dumps(l["payload"]).encode())
    for s in range(1, 7):
        rx = [l["_rx"] for l in subs if l["key"] == keys.telemetry(s)]
        assert len(rx) >= 10, (s, len(rx))
        gaps = np.diff(rx)
        hz = 1.0 / np.median(gaps)
        assert 0.6 * TELEMETRY_HZ < hz < 1.4 * TELEMETRY_HZ, (s, hz)
    assert any(l["key"] == keys.estimate for l in subs)
    assert any(l["key"] == keys.status for l in subs)
    alive = {l["key"] for l in flown["lines"] if l["via"] == "liveliness" and l["alive"]}
    assert {keys.alive_vehicle(s) for s in range(1, 7)} <= alive


def test_the_run_tlog_replays_every_vehicles_positions(flown: dict) -> None:
    scen = flown["scenario"]
    home = Home(scen.home.lat, scen.home.lon)
    conn = mavutil.mavlink_connection(str(flown["out"] / "run.tlog"))
    seen: dict[int, list[tuple[float, float, float]]] = {}
    while (msg := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        x, y = home.to_local(msg.lat / 1e7, msg.lon / 1e7)
        seen.setdefault(msg.get_srcSystem(), []).append((msg.time_boot_ms / 1000.0, x, y))
    conn.close()
    assert sorted(seen) == [1, 2, 3, 4, 5, 6]
    truth = json.loads((flown["out"] / "truth.json").read_text())
    for s, samples in seen.items():
        arr = np.array(samples)
        assert len(arr) > 20 and arr[-1, 0] - arr[0, 0] > 15.0
        track = np.array(truth["vehicles"][str(s)]["track"])  # [t, x, y] at 1 Hz, simulated seconds
        for t, x, y in track[track[:, 0] <= arr[-1, 0]]:
            i = int(np.argmin(np.abs(arr[:, 0] - t)))
            if abs(arr[i, 0] - t) < 0.3:
                # within what the vehicle flies between the two samples, plus lat/lon rounding
                assert np.hypot(arr[i, 1] - x, arr[i, 2] - y) < 6.0 * abs(arr[i, 0] - t) + 0.5, (s, t)


def test_snapshots_png_is_drawn_from_the_run(flown: dict) -> None:
    img = mpimg.imread(flown["snapshots"])
    assert img.shape[0] > 200 and img.shape[1] > 1000
    assert (flown["out"] / "error-vs-distance.png").exists()
