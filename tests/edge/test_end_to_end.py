"""The real GCS flying the stub, with the fan-out attached.

One short flight of the paper scenario (``gcs.app.run.fly``: the stub as its own process
over real UDP, the GCS in this one) with a ``ZenohSink``, while a separate ``antijam
watch --json`` process listens over real zenoh: telemetry of all six vehicles arrived
at about the configured rate, estimates arrived, everything validated. The demo's
run.tlog (replayed against the stub's ground truth) and snapshots.png are checked on
the one demo run of tests/app/test_demo.py.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.edge.fanout import Keys, ZenohSink
from gcs.edge.payloads import parse_payload
from models.world.scenario import Scenario, parse_scenario
from tests.edge.helpers import WatchProcess, free_endpoint

SPEED = 5.0
TELEMETRY_HZ = 4.0


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> dict:
    from gcs.app.run import fly

    out = tmp_path_factory.mktemp("demo")
    scenario = parse_scenario({**Scenario().model_dump(), "duration_s": 30.0})
    ep = free_endpoint()
    zsink = ZenohSink(listen=ep, telemetry_hz=TELEMETRY_HZ, estimate_hz=2.0, status_hz=1.0)
    watch = WatchProcess(ep)
    try:
        assert watch.wait_for(lambda ls: any(l["key"].endswith("alive/gcs") for l in ls), 30)
        result = fly(scenario, out, SPEED, sinks=[zsink], progress=None)
        lines = watch.wait_for(lambda ls: False, 0.5)
    finally:
        zsink.close()
        err = watch.stop()
    return {"out": out, "scenario": scenario, "lines": lines, "err": err, "report": result.report, "bad": watch.bad}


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
