"""A newcomer's first hour (issue 18), walked in order, as the README tells it.

``antijam demo`` with ``antijam watch --json`` beside it (the session's shared demo,
tests/app/conftest.py) and the terminal view under tmux at 80x24; the .tlog a replay
would open; then the two demos that must fail: a jammer at the target (refused up
front, one line) and ``--no-avoidance`` (vehicles jammed: exit 1).
"""
from __future__ import annotations

import json
import subprocess
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from gcs.edge.fanout import Keys
from tests.edge.helpers import ROOT


def _demo(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs.cli", "demo", "--quiet", "--no-zenoh", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout_s)


def _tlog(path: Path) -> tuple[list[tuple[float, str, int]], float | None]:
    """(stamp, type, sysid) of every record, and the stamp of the first plan STATUSTEXT."""
    conn = mavutil.mavlink_connection(str(path))
    records, first_plan = [], None
    while (m := conn.recv_match()) is not None:
        records.append((m._timestamp, m.get_type(), m.get_srcSystem()))
        if first_plan is None and m.get_type() == "STATUSTEXT" and m.text.startswith("plan "):
            first_plan = m._timestamp
    conn.close()
    return records, first_plan


def _check_watch(demo: dict[str, Any]) -> None:
    keys = Keys()
    seen = {s for s in range(1, 7) if any(l["key"] == keys.telemetry(s) for l in demo["watch"])}
    assert seen == {1, 2, 3, 4, 5, 6}, (seen, demo["watch_err"][-500:])
    assert any(l["key"] == keys.status for l in demo["watch"])


def _check_screen(demo: dict[str, Any]) -> None:
    if demo["screen"] is None:
        pytest.skip("tmux is not installed here (apt-get install -y tmux): the 80x24 view is not checked")
    screen, joined = demo["screen"]
    lines = screen.rstrip("\n").splitlines()
    assert lines and lines[0].startswith("antijam watch"), screen  # the header is on screen
    # a wrapped row is two screen lines that ``-J`` joins back into one; the two captures are
    # a moment apart and the view redraws 4 times a second (its "heard" ages tick), so the
    # line count is compared, not the text
    assert len(lines) == len(joined.rstrip("\n").splitlines()), "a row wrapped:\n" + screen
    rows = [l for l in lines if l[:5].strip().isdigit()]
    assert [int(l[:5]) for l in rows] == [1, 2, 3, 4, 5, 6], screen
    assert "target (" in lines[1], screen


def _check_tlog(demo: dict[str, Any]) -> None:
    rep = json.loads((demo["out"] / "report.json").read_text())
    records, first_plan = _tlog(demo["out"] / "run.tlog")
    assert first_plan is not None
    span_s = records[-1][0] - first_plan  # vehicle time: the replay runs at flight speed
    assert abs(span_s - rep["mission_time_s"]) < 1.0, (span_s, rep["mission_time_s"])
    gps: dict[int, list[float]] = defaultdict(list)
    for stamp, kind, sysid in records:
        if kind == "GPS_RAW_INT":
            gps[sysid].append(stamp)
    assert sorted(gps) == [1, 2, 3, 4, 5, 6]
    for sysid, stamps in gps.items():
        hz = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        assert hz >= 1.0, (sysid, hz)


def test_a_newcomers_first_hour(demo: dict[str, Any], tmp_path: Path) -> None:
    r = demo["proc"]
    rep = json.loads((demo["out"] / "report.json").read_text())
    ok = rep["reached"] == [1, 2, 3, 4, 5, 6] and not rep["jammed"]
    assert r.returncode == (0 if ok else 1), (r.returncode, rep["reached"], rep["jammed"], r.stderr[-500:])
    _check_watch(demo)
    _check_tlog(demo)

    at_target = tmp_path / "jammer-at-target.toml"
    at_target.write_text("[[jammers]]\nx = 300.0\ny = 0.0\nA = 0.966\n")
    r = _demo("--scenario", str(at_target), "--out", str(tmp_path / "refused"), timeout_s=60)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and "danger radius" in r.stderr, r.stderr
    assert not (tmp_path / "refused" / "report.json").exists()  # refused before anything flew

    r = _demo("--no-avoidance", "--speed", "30", "--out", str(tmp_path / "straight"))
    rep = json.loads((tmp_path / "straight" / "report.json").read_text())
    assert rep["jammed"] and r.returncode == 1, (r.returncode, rep["jammed"], r.stderr[-500:])
    assert "antijam demo: failed:" in r.stderr.strip().splitlines()[-1]

    _check_screen(demo)  # last: it skips where tmux is missing
