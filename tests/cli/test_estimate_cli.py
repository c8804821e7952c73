"""``antijam estimate`` as a real subprocess: JSON lines in, JSON lines out."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from models.world.formation import slots
from models.world.jamming import Jammer, disruption, disruption_rate

ROOT = Path(__file__).resolve().parents[2]


def _estimate(lines: list[str], *extra: str) -> tuple[int, list[dict], str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "estimate", *extra], cwd=ROOT, text=True,
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    try:
        out, err = proc.communicate("\n".join(lines) + "\n", timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("antijam estimate did not finish in 60 s")
    return proc.returncode, [json.loads(s) for s in out.splitlines()], err


def _line(jammer: Jammer, window_packets: int | None = None, p_scale: float = 1.0) -> str:
    pos = slots(6, "triangle", 12.0, 0.4) + [30.0, -20.0]
    vel = np.tile([4.0, 3.0], (6, 1))
    p = disruption(pos, [jammer]) * p_scale
    dp = disruption_rate(pos, vel, [jammer])
    vehicles = [{"x": a[0], "y": a[1], "vx": v[0], "vy": v[1], "p": q, "dpdt": d} for a, v, q, d in zip(pos, vel, p, dp)]
    body: dict = {"comm_range_m": 20, "vehicles": vehicles}
    if window_packets:
        body["window_packets"] = window_packets
    return json.dumps(body)


def test_round_trips_a_snapshot_of_the_jamming_model() -> None:
    # Noise-free P: the likelihood alone returns the truth; the GCN posterior (the default)
    # is pulled by its prior by a metre or so (test_the_posterior_round_trips_a_snapshot).
    jam = Jammer(70.0, 5.0, 0.966)
    rc, out, _ = _estimate([_line(jam)], "--no-gcn")
    assert rc == 0 and len(out) == 1
    got = out[0]
    assert got["informative"] is True
    assert got["x"] == pytest.approx(jam.x, abs=0.05) and got["y"] == pytest.approx(jam.y, abs=0.05)
    assert got["A"] == pytest.approx(jam.A, abs=1e-4)
    assert got["r_tau_m"] == pytest.approx(jam.r_tau(0.5), abs=0.05)
    assert got["pos_std_m"] > 0 and got["r_tau_std_m"] > 0
    assert np.allclose(np.array(got["cov_xy"]), np.array(got["cov_xy"]).T)


def test_the_posterior_round_trips_a_snapshot() -> None:
    from gcs.cli.estimate import parse_line
    from models.estimator.snapshot_estimator import SnapshotEstimator

    jam = Jammer(70.0, 5.0, 0.966)
    lines = [_line(jam), _line(jam, window_packets=100)]
    rc, out, _ = _estimate(lines)
    assert rc == 0 and len(out) == 2
    est = SnapshotEstimator()
    for text, got in zip(lines, out):
        want = est.estimate(parse_line(text).to_snapshot()).jammers[0].to_dict()
        assert got["informative"] is True
        for key in ("x", "y", "A", "r_tau_m", "pos_std_m", "r_tau_std_m"):
            assert got[key] == pytest.approx(want[key], rel=1e-9, abs=1e-9)
        err = np.array([got["x"] - jam.x, got["y"] - jam.y])
        assert err @ np.linalg.solve(np.array(got["cov_xy"]), err) <= 4.605  # the truth is inside the 90% region
        assert abs(got["r_tau_m"] - jam.r_tau(0.5)) <= 1.645 * got["r_tau_std_m"]


def test_bad_lines_are_reported_and_the_run_goes_on() -> None:
    good = _line(Jammer(60.0, -10.0, 0.97))
    bad_p = json.loads(good)
    bad_p["vehicles"][2]["p"] = 1.5
    unknown = json.loads(good)
    unknown["vehicles"][0]["z"] = 3.0
    rc, out, err = _estimate([good, "not json", json.dumps(bad_p), json.dumps(unknown), good])
    assert rc == 2 and len(out) == 5
    assert out[1]["error"].startswith("line 2: not JSON")
    assert out[2]["error"].startswith("line 3: vehicles.2.p:")
    assert out[3]["error"] == "line 4: vehicles.0.z: unknown key"
    assert out[0]["informative"] and out[4]["x"] == pytest.approx(out[0]["x"])
    assert err.count("error: line") == 3


def test_no_measured_loss_says_so() -> None:
    rc, out, _ = _estimate([_line(Jammer(500.0, 0.0, 0.966), window_packets=20, p_scale=0.0)])
    assert rc == 0
    assert out[0]["informative"] is False and out[0]["x"] is None and out[0]["pos_std_m"] is None
    assert out[0]["min_distance_r_tau"] > 2.5


def test_estimate_help_gives_the_input_format() -> None:
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "estimate", "--help"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and '"vehicles": [{"x"' in r.stdout and "window_packets" in r.stdout
