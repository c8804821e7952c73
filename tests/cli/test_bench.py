"""``antijam bench --smoke`` as a real subprocess: every row printed, the JSON last line has the keys.

``--smoke`` is ``--quick`` with the least of each benchmark (``gcs.cli.bench.PRESETS``):
the same code end to end, seconds instead of half a minute; the README's figures come
from ``--quick`` and the full run, not from this.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _bench(*args: str, timeout_s: float = 150.0) -> subprocess.CompletedProcess:
    try:
        return subprocess.run([sys.executable, "-m", "gcs.cli", "bench", *args], cwd=ROOT, text=True,
                              capture_output=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f"antijam bench {' '.join(args)} did not finish in {timeout_s} s")


def test_smoke_bench_prints_every_row(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    proc = _bench("--smoke", "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "[bench]" in proc.stderr  # progress on stderr
    lines = proc.stdout.strip().splitlines()
    res = json.loads(lines[-1])
    assert json.loads(out.read_text()) == res
    assert res["errors"] == {}, res["errors"]
    assert res["preset"] == "smoke" and "## antijam bench --smoke" in proc.stdout
    assert set(res["tick_ms"]) == {"6", "50", "200", "1000"}
    for n, t in res["tick_ms"].items():
        assert 0 < t["median"] <= t["p99"], (n, t)
        assert f"| {n} |" in proc.stdout
    ing = res["ingest"]
    assert ing["gcs_msgs_per_s"] > 0 and ing["pymavlink_msgs_per_s"] > 0
    assert ing["ratio"] == pytest.approx(ing["gcs_msgs_per_s"] / ing["pymavlink_msgs_per_s"], rel=0.01)
    assert {(u["items"], u["loss"]) for u in res["upload"]} >= {(10, 0.0), (100, 0.0), (10, 0.1)}
    assert all(u["ok"] == u["runs"] and u["median_s"] > 0 for u in res["upload"])
    assert all(u["ideal_s"] > 0 and u["over_ideal"] > 0 and u["delay_ms"] == 0 and u["timers"] == "rto"
               for u in res["upload"])
    assert res["fanout"]["received_per_s"] > 0 and res["fanout"]["latency_ms"]["n"] > 0
    assert [s["vehicles"] for s in res["simspeed"]] == [6, 100] and all(s["sim_per_wall"] > 0 for s in res["simspeed"])
    for title in ("1. Tick latency", "Graph", "2. Telemetry ingest", "3. Mission upload", "4. Fan-out",
                  "5. Simulation speed", "Goals"):
        assert title in proc.stdout


def test_unknown_benchmark_is_one_line_and_exit_2() -> None:
    proc = _bench("--only", "tick,warp", timeout_s=60.0)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "warp" in proc.stderr
