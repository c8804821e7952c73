"""GcsRecord stays bounded over a daemon's days (issue 13 item 17) and report.json keeps its contract."""
from __future__ import annotations

import gcs.app.report as report
from gcs.app.report import FIRST_ALERTS, MAX_ESTIMATES, RECENT_ALERTS, GcsRecord, build_report


def _estimate(t: float) -> dict:
    return {"t": t, "x": 10.0, "y": 0.0, "centroid": (0.0, 0.0)}


def test_estimates_keep_the_newest_and_count_the_dropped() -> None:
    rec = GcsRecord()
    for i in range(MAX_ESTIMATES + 7):
        rec.add_estimate(_estimate(float(i)))
    assert len(rec.estimates) == MAX_ESTIMATES and rec.estimates_dropped == 7
    assert rec.estimates[0]["t"] == 7.0 and rec.estimates[-1]["t"] == MAX_ESTIMATES + 6.0
    truth = {"vehicles": {}, "jammers": [{"x": 10.0, "y": 0.0, "r_tau_m": 50.0}]}
    assert len(build_report(truth, rec, 100.0)["estimate_error_m"]) == MAX_ESTIMATES


def test_the_estimate_log_carries_the_danger_radius_and_its_uncertainty() -> None:
    rec = GcsRecord()
    rec.add_estimate({"t": 1.0, "x": 13.0, "y": 4.0, "r_tau_m": 31.234, "zone_std_m": 6.789, "centroid": (0.0, 0.0)})
    rec.add_estimate({"t": 1.5, "x": 13.0, "y": 4.0, "r_tau_m": float("nan"), "zone_std_m": float("inf"),
                      "centroid": (0.0, 0.0)})  # not finite: left out, never written as NaN into the JSON
    truth = {"vehicles": {}, "jammers": [{"x": 10.0, "y": 0.0, "r_tau_m": 30.0}]}
    first, second = build_report(truth, rec, 100.0)["estimate_error_m"]
    assert first == {"t": 1.0, "error_m": 5.0, "swarm_distance_m": 10.0, "r_tau_m": 31.23, "zone_std_m": 6.79}
    assert set(second) == {"t", "error_m", "swarm_distance_m"}


def test_alerts_keep_the_first_for_the_report_and_the_newest_for_status() -> None:
    rec = GcsRecord()
    n = 3 * FIRST_ALERTS + RECENT_ALERTS
    assert all(rec.add_alert(f"alert {i}") for i in range(n))
    assert not rec.add_alert(f"alert {n - 1}")  # said already: once only
    assert rec.alerts == [f"alert {i}" for i in range(FIRST_ALERTS)] and rec.alerts_total == n
    assert list(rec.recent_alerts) == [f"alert {i}" for i in range(n - RECENT_ALERTS, n)]
    assert build_report({"vehicles": {}}, rec, 100.0)["alerts"] == rec.alerts  # the first 50, as before


def test_the_alert_texts_remembered_are_bounded_and_a_forgotten_one_is_said_again(monkeypatch) -> None:
    monkeypatch.setattr(report, "MAX_ALERT_TEXTS", 8)
    rec = GcsRecord()
    for i in range(100):
        rec.add_alert(f"plan for sysid 1 not sent: {i}")
    assert len(rec._said) == 8
    assert rec.said("plan for sysid 1 not sent: 99") and not rec.said("plan for sysid 1 not sent: 0")
    assert rec.add_alert("plan for sysid 1 not sent: 0") and rec.alerts_total == 101
