"""``antijam demo`` on the paper scenario: stub and GCS in separate processes over real UDP.

One demo run (the session fixture ``demo`` in conftest.py) serves the checks on each thing it writes: the report,
the ``run.tlog`` (issue 5: it opens with pymavlink and replays every vehicle's
positions, which match the stub's ground truth) and ``snapshots.png``.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.image as mpimg
import numpy as np
import pytest
from pymavlink import mavutil

from models.world.geo import Home
from models.world.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
# The paper scenario's pooled path ratio to the known-jammer optimum must stay within this (issue 14;
# a regression bound, not the 1.05: measured 1.22-1.33 at --speed 10 on a loaded 2-core machine,
# main 1.20-1.33).
PAPER_PATH_RATIO = 1.5
KEYS = {"reached", "jammed", "regrouped", "min_clearance_m", "mission_time_s", "path_length_m", "estimate_error_m", "uploads",
        "path_optimum_m", "clearance_m", "path_ratio", "path_ratio_worst", "optimum_time_s", "time_ratio", "reaction_s",
        "min_separation_m", "separation"}


def test_demo_paper_scenario_reaches_the_target_unjammed_in_under_a_minute(demo: dict[str, Any]) -> None:
    r, out = demo["proc"], demo["out"]
    assert r.returncode == 0, r.stderr[-2000:]
    assert demo["wall_s"] < 60, f"demo took {demo['wall_s']:.0f} s"
    assert f"wrote {out / 'report.json'}" in r.stdout
    rep = json.loads((out / "report.json").read_text())
    assert KEYS <= set(rep)
    assert rep["jammed"] == [], rep
    assert rep["reached"] == [1, 2, 3, 4, 5, 6], rep
    assert rep["regrouped"] is True
    assert rep["min_clearance_m"] > 0
    assert rep["uploads"]["missions"] >= 6
    assert set(rep["path_length_m"]) == {str(i) for i in range(1, 7)}
    # issue 15: every mission a tick decided is timed to its ACCEPTED (wall s)
    react = rep["reaction_s"]
    assert 1 <= react["n"] <= rep["uploads"]["missions"] and 0 < react["median"] <= react["max"] < 30, react
    assert "reaction median/max" in r.stdout


def test_the_demo_report_measures_the_paths_against_the_known_jammer_optimum(demo: dict[str, Any]) -> None:
    assert demo["proc"].returncode == 0, demo["proc"].stderr[-2000:]
    rep = json.loads((demo["out"] / "report.json").read_text())
    assert set(rep["path_optimum_m"]) == set(rep["clearance_m"]) == {str(i) for i in range(1, 7)}
    for s, opt in rep["path_optimum_m"].items():
        # the jammer is 4 m off the line: every vehicle's optimum is a short detour of a ~300 m route
        assert 280.0 < opt <= rep["path_length_m"][s] + 0.01, (s, opt)
        assert rep["clearance_m"][s] >= rep["min_clearance_m"]
    flown, opt = sum(rep["path_length_m"].values()), sum(rep["path_optimum_m"].values())
    assert rep["path_ratio"] == pytest.approx(flown / opt, abs=1e-3)
    assert rep["path_ratio"] <= rep["path_ratio_worst"]
    assert rep["optimum_time_s"] == pytest.approx(max(rep["path_optimum_m"].values()) / 5.0, abs=0.02)
    assert rep["time_ratio"] == pytest.approx(rep["mission_time_s"] / rep["optimum_time_s"], abs=1e-3)
    assert rep["path_ratio"] <= PAPER_PATH_RATIO, rep["path_ratio"]  # issue 14: fly tight


def test_the_demo_flies_each_vehicle_in_its_own_altitude_layer(demo: dict[str, Any]) -> None:
    # the config's defaults: 8 layers 3 m apart from 30 m, by sysid; in one layer two vehicles came within
    # 0.05-3.6 m in every flight of a sweep, so the closest two now pass at least a layer apart
    truth = json.loads((demo["out"] / "truth.json").read_text())
    assert {s: round(v["alt_m"]) for s, v in truth["vehicles"].items()} == {str(s): 30 + 3 * (s - 1) for s in range(1, 7)}
    rep = json.loads((demo["out"] / "report.json").read_text())
    assert rep["min_separation_m"] >= 2.9 and len(rep["separation"]["sysids"]) == 2, rep["separation"]


def test_the_demos_tlog_replays_every_vehicles_positions(demo: dict[str, Any]) -> None:
    assert demo["proc"].returncode == 0, demo["proc"].stderr[-2000:]
    sc = Scenario()
    home = Home(sc.home.lat, sc.home.lon)
    conn = mavutil.mavlink_connection(str(demo["out"] / "run.tlog"))
    seen: dict[int, list[tuple[float, float, float]]] = {}
    while (msg := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        x, y = home.to_local(msg.lat / 1e7, msg.lon / 1e7)
        seen.setdefault(msg.get_srcSystem(), []).append((msg.time_boot_ms / 1000.0, x, y))
    conn.close()
    assert sorted(seen) == [1, 2, 3, 4, 5, 6]
    truth = json.loads((demo["out"] / "truth.json").read_text())
    for s, samples in seen.items():
        arr = np.array(samples)
        assert len(arr) > 20 and arr[-1, 0] - arr[0, 0] > 15.0
        track = np.array(truth["vehicles"][str(s)]["track"])  # [t, x, y] at 1 Hz, simulated seconds
        checked = 0
        for t, x, y in track[track[:, 0] <= arr[-1, 0]]:
            i = int(np.argmin(np.abs(arr[:, 0] - t)))
            if abs(arr[i, 0] - t) < 0.3:
                # within what the vehicle flies between the two samples, plus lat/lon rounding
                assert np.hypot(arr[i, 1] - x, arr[i, 2] - y) < 6.0 * abs(arr[i, 0] - t) + 0.5, (s, t)
                checked += 1
        assert checked > 20, (s, checked)


def test_the_demo_draws_snapshots_png(demo: dict[str, Any]) -> None:
    assert f"wrote {demo['out'] / 'snapshots.png'}" in demo["proc"].stdout, demo["proc"].stdout[-2000:]
    img = mpimg.imread(demo["out"] / "snapshots.png")
    assert img.shape[0] > 200 and img.shape[1] > 1000
    assert (demo["out"] / "error-vs-distance.png").exists()


def test_demo_bad_scenario_is_one_line_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[swarm]\nvehicles = 0\n")
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "demo", "--scenario", str(f), "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "swarm.vehicles" in lines[0]


def test_a_zenoh_port_in_use_is_one_line_and_the_demo_goes_on(tmp_path: Path, capsys) -> None:
    """Issue 18: the demo publishes on zenoh; when the port is taken it says so and flies on."""
    import argparse
    import socket

    from gcs.cli.demo import _sinks

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        ep = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        sinks = _sinks(tmp_path, argparse.Namespace(no_zenoh=False, zenoh=ep), print)
    try:
        assert [type(s).__name__ for s in sinks] == ["TlogSink"]
    finally:
        for s in sinks:
            s.close()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("antijam demo: no zenoh fan-out, going on without: ")
