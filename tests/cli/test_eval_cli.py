"""``antijam eval --quick`` as a real subprocess: every row and check is printed."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _eval(*args: str) -> subprocess.CompletedProcess:
    try:
        return subprocess.run([sys.executable, "-m", "gcs.cli", "eval", *args], cwd=ROOT, text=True,
                              capture_output=True, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("antijam eval --quick did not finish in 120 s")


def test_quick_eval_prints_every_row(tmp_path: Path) -> None:
    out = tmp_path / "table.json"
    proc = _eval("--quick", "--json", "--cases", "120", "--flights", "2", "--seed", "3", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "[eval]" in proc.stderr  # progress on stderr
    got = json.loads(proc.stdout)
    assert json.loads(out.read_text()) == got
    seen = {(r["noise"], r["band"], r["estimator"]) for r in got["rows"]}
    noises = {"window 20", "window 100", "log-normal 10%"}
    estimators = {r["estimator"] for r in got["rows"]}
    assert {"weighted centroid", "LS on ln P, multi-start", "Cramér-Rao bound", "tracker (flights)", "track Cramér-Rao bound"} <= estimators
    assert any("antijam estimate" in e for e in estimators)
    assert {"GCN", "LS on ln P, track window"} <= estimators  # the GCN alone; LS on the tracker's own track
    assert got["ood_rows"] and any("on the same track" in c["check"] for c in got["posterior_checks"])
    for noise in noises:
        for band in ("> 100", "60-100", "30-60", "< 30"):
            assert (noise, band, "LS on ln P, multi-start") in seen
    for r in got["rows"]:
        assert r["cases"] > 0 and 0.0 <= r["no_loss_share"] <= 1.0
    assert {"snapshot_ms_median", "batch1000_ms"} <= set(got["timing_ms"])
    assert len(got["checks"]) == 9 and all(isinstance(c["ok"], bool) for c in got["checks"])


def test_markdown_table_and_bad_option() -> None:
    proc = _eval("--quick", "--cases", "60", "--flights", "1")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("| noise | distance (m) | estimator |")
    assert "| check | value | reference | holds |" in proc.stdout
    bad = _eval("--cases", "3")
    assert bad.returncode == 2 and "--cases" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_eval_out_in_a_missing_folder_is_refused_before_the_work(tmp_path: Path) -> None:
    """Issue 18: it gave a traceback after all the work was done."""
    from gcs.cli import main

    assert main(["eval", "--quick", "--out", str(tmp_path / "missing" / "table.md")]) == 2
