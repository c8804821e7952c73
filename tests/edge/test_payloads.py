"""The zenoh payload models: built from the sink's plain values, round-tripped, bad ones refused."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gcs.edge import payloads
from gcs.edge.payloads import PayloadError, parse_payload
from models.estimator.snapshot import Estimate, JammerEstimate
from tests.edge.helpers import estimate, plan_report, status_report, vehicle_report


def test_telemetry_carries_the_design_fields_and_round_trips() -> None:
    p = payloads.telemetry_from(vehicle_report(3, 12.0))
    doc = json.loads(p.to_json())
    for f in ("schema", "t", "sysid", "x", "y", "lat", "lon", "vx", "vy", "p", "link", "alt_m", "mode", "armed",
              "mission_progress", "p_source", "link_loss"):
        assert f in doc, f
    assert doc["schema"] == "antijam/telemetry/1" and doc["sysid"] == 3 and doc["x"] == 60.0
    assert doc["mission_progress"] == pytest.approx(1 / 3)
    assert parse_payload("k", p.to_json()) == p


def test_estimate_lists_jammers_with_uncertainty() -> None:
    e = Estimate([JammerEstimate(150.0, 4.0, 0.966, 20.0, np.diag([16.0, 9.0]), 2.5),
                  JammerEstimate(10.0, 2.0, 0.9, 6.6)], informative=True)
    doc = json.loads(payloads.estimate_from(7.5, e).to_json())
    assert doc["schema"] == "antijam/estimate/1" and doc["t"] == 7.5 and doc["informative"] is True
    first, second = doc["jammers"]
    assert (first["x"], first["y"], first["r_tau_m"]) == (150.0, 4.0, 20.0)
    assert first["pos_std_m"] == pytest.approx(4.0) and first["r_tau_std_m"] == 2.5
    assert second["pos_std_m"] == pytest.approx(1000.0)  # the default: knows nothing


def test_estimate_with_infinite_uncertainty_still_encodes() -> None:
    e = Estimate([JammerEstimate(1.0, 2.0, 0.9, 5.0, np.diag([math.inf, math.inf]), math.inf)], informative=False)
    doc = json.loads(payloads.estimate_from(0.0, e).to_json())
    assert math.isfinite(doc["jammers"][0]["pos_std_m"]) and doc["informative"] is False


def test_plan_and_status_round_trip() -> None:
    plan = payloads.plan_from(plan_report(2, 3.0))
    assert parse_payload("k", plan.to_json()) == plan
    stats = payloads.FanoutStats(published=4, call_us_mean=2.0, call_us_max=9.0, telemetry_hz=5.0)
    status = payloads.status_from(status_report(4.0, 40, lost=[5]), stats)
    back = parse_payload("k", status.to_json())
    assert back == status and back.lost == [5] and back.fanout.telemetry_hz == 5.0


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"{not json", "not JSON"),
        (b"[1, 2]", "not a JSON object"),
        (b'{"schema": "antijam/other/9", "t": 0}', "unknown schema"),
        (b'{"schema": "antijam/plan/1", "t": 0, "sysid": 0, "waypoints": [], "reason": "x", "uploaded": true}', "sysid"),
    ],
)
def test_bad_payloads_are_one_line_naming_key_and_reason(data: bytes, reason: str) -> None:
    with pytest.raises(PayloadError) as err:
        parse_payload("antijam/default/vehicle/1/plan", data)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("antijam/default/vehicle/1/plan:") and reason in msg


def test_unknown_fields_are_refused() -> None:
    doc = json.loads(payloads.telemetry_from(vehicle_report(1, 0.0)).to_json())
    doc["surprise"] = 1
    with pytest.raises(PayloadError, match="surprise"):
        parse_payload("k", json.dumps(doc).encode())
