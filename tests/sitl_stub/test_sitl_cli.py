"""``antijam sitl`` / ``python -m sitl_stub`` as a program: bad input, ports in use, signals, truth file."""
from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl_stub.__main__ import main
from tests.sitl_stub.helpers import free_base_port

STUB = [sys.executable, "-m", "sitl_stub"]
ANTIJAM = Path(sys.executable).parent / "antijam"


def _run(args: list[str], timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(STUB + args, capture_output=True, text=True, timeout=timeout)


def test_a_bad_scenario_file_is_one_line_naming_the_field_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[swarm]\nvehicles = 0\n")
    r = _run(["--scenario", str(bad)])
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"antijam sitl: error: {bad}: swarm.vehicles: ")


def test_other_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", str(tmp_path / "missing.toml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"antijam sitl: error: {tmp_path / 'missing.toml'}: cannot read") and err.count("\n") == 1
    assert main(["--speed", "-1"]) == 2
    assert capsys.readouterr().err == "antijam sitl: error: --speed: must be in (0, 1000], got -1.0\n"
    assert main(["--duration", "0"]) == 2
    assert capsys.readouterr().err.startswith("antijam sitl: error: --duration: ")
    assert main(["--print-schema"]) == 0
    assert "swarm" in json.loads(capsys.readouterr().out)["properties"]


def test_a_port_in_use_is_one_clear_line_and_exit_2() -> None:
    base = free_base_port(6)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        taken.bind(("127.0.0.1", base + 3))
        r = _run(["--base-port", str(base), "--quiet", "--duration", "1"])
    finally:
        taken.close()
    assert r.returncode == 2
    assert r.stderr.strip() == f"antijam sitl: error: UDP port 127.0.0.1:{base + 3} (vehicle 4) is in use"


def test_smoke_run_prints_progress_writes_truth_and_exits_0(tmp_path: Path) -> None:
    truth = tmp_path / "truth.json"
    base = free_base_port(6)
    r = _run(["--duration", "5", "--speed", "10", "--base-port", str(base), "--truth-out", str(truth)])
    assert r.returncode == 0, r.stderr
    progress = [ln for ln in r.stderr.splitlines() if ln.startswith("sitl t=")]
    assert progress and "(end)" in progress[-1] and "6 vehicles" in progress[-1]
    doc = json.loads(truth.read_text())
    assert doc["t_s"] >= 5.0 and doc["p_tau"] == 0.5 and doc["comm_range_m"] == 20.0
    r_tau = doc["jammers"][0]["r_tau_m"]
    assert doc["jammers"] == [{"model": "paper", "x": 150.0, "y": 4.0, "A": 0.966, "k": 1.0, "r_tau_m": r_tau, "r50_m": r_tau}]
    assert abs(r_tau - 20.04) < 0.05 and doc["discs"] == [[150.0, 4.0, round(r_tau, 3)]]
    assert sorted(doc["vehicles"]) == ["1", "2", "3", "4", "5", "6"]
    v = doc["vehicles"]["1"]
    assert v["jammed"] is False and v["jammed_at_s"] is None and v["mission_done"] is False
    assert len(v["track"]) >= 5 and v["path_length_m"] == 0.0
    assert abs(v["min_clearance_m"] - (150.0 - v["x"] - 20.04)) < 1.0 and doc["min_clearance_m"] <= v["min_clearance_m"]
    assert v["contour_distance_m"] == v["clearance_m"] == v["min_contour_distance_m"] == v["min_clearance_m"]  # P_tau 0.5


def test_sigterm_and_sigint_stop_it_cleanly(tmp_path: Path) -> None:
    for sig in (signal.SIGTERM, signal.SIGINT):
        truth = tmp_path / f"truth-{sig}.json"
        proc = subprocess.Popen(STUB + ["--base-port", str(free_base_port(6)), "--truth-out", str(truth)],
                                stderr=subprocess.PIPE, text=True)
        try:
            first = proc.stderr.readline()  # type: ignore[union-attr]
            assert first.startswith("sitl t=")
            time.sleep(0.3)
            proc.send_signal(sig)
            assert proc.wait(timeout=10) == 0
            assert json.loads(truth.read_text())["vehicles"]
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=5)


def test_the_antijam_command_runs_the_stub() -> None:
    r = subprocess.run([str(ANTIJAM), "sitl", "--help"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and r.stdout.startswith("usage: antijam sitl")
