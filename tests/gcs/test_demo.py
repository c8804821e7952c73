"""``antijam demo`` on the paper scenario: stub and GCS in separate processes over real UDP."""
from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
KEYS = {"reached", "jammed", "regrouped", "min_clearance_m", "mission_time_s", "path_length_m", "estimate_error_m", "uploads"}


def test_demo_paper_scenario_reaches_the_target_unjammed_in_under_a_minute(tmp_path: Path) -> None:
    out = tmp_path / "run"
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "demo", "--out", str(out), "--speed", "10"],
                       cwd=ROOT, capture_output=True, text=True, timeout=90)
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr[-2000:]
    assert wall < 60, f"demo took {wall:.0f} s"
    assert f"wrote {out / 'report.json'}" in r.stdout
    rep = json.loads((out / "report.json").read_text())
    assert KEYS <= set(rep)
    assert rep["jammed"] == [], rep
    assert rep["reached"] == [1, 2, 3, 4, 5, 6], rep
    assert rep["regrouped"] is True
    assert rep["min_clearance_m"] > 0
    assert rep["uploads"]["missions"] >= 6
    assert set(rep["path_length_m"]) == {str(i) for i in range(1, 7)}


def test_demo_bad_scenario_is_one_line_exit_2(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[swarm]\nvehicles = 0\n")
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "demo", "--scenario", str(f), "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "swarm.vehicles" in lines[0]
