"""``antijam sweep``: a small seeded sweep end to end, and its bad input."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from gcs.cli.sweep import scenario_for, totals
from tests.edge.helpers import alive, children

ROOT = Path(__file__).resolve().parents[2]


def test_random_scenarios_are_seeded_per_index_and_follow_the_documented_distribution() -> None:
    assert scenario_for(1, 3) == scenario_for(1, 3)  # reproducible
    assert scenario_for(1, 3) != scenario_for(2, 3)
    counts = {1: 0, 2: 0}
    for i in range(60):
        sc = scenario_for(7, i)
        start = np.array([sc.swarm.start.x, sc.swarm.start.y])
        target = np.array([sc.target.x, sc.target.y])
        assert 240.0 <= np.linalg.norm(target - start) <= 340.0
        counts[len(sc.jammers)] += 1
        u = (target - start) / np.linalg.norm(target - start)
        for j in sc.jammers:
            r = j.r_tau_m
            assert 8.0 <= r <= 40.0
            c = np.array([j.x, j.y])
            keep_off = max(2.5 * r, r + 40.0) - 0.2  # coordinates are rounded to 0.1 m
            assert np.linalg.norm(c - start) > keep_off and np.linalg.norm(c - target) > keep_off
            across = abs(u[0] * (c - start)[1] - u[1] * (c - start)[0])
            assert across <= r + 10.0 + 0.2  # the danger disc meets the swarm's straight corridor
    assert counts[1] > counts[2] > 5


def test_small_sweep_prints_totals_as_json(tmp_path: Path) -> None:
    # at the sweep's default x10. Not x20: the GCS's planning and uploads take wall time, twice as much
    # vehicle time at x20 (a re-plan decided at t=51.6 s was planned at 58.3 s), and 2 flights of 5 at
    # x20 lost a vehicle (session 14; 18-21 m of clearance in 4 of 4 at x10)
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "1", "--seed", "1", "--parallel", "1", "--json",
                        "--out", str(tmp_path / "sweep")],
                       cwd=ROOT, capture_output=True, text=True, timeout=200)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.strip().splitlines()
    last = json.loads(lines[-1])
    assert set(last) == {"n", "succeeded", "jammed", "worst_clearance_m", "worst_separation_m", "path_ratio",
                         "path_ratio_worst", "time_ratio", "reaction_s"}
    assert 0 < last["worst_separation_m"] < 1000  # two vehicles flew: measured, finite
    assert 0 < last["reaction_s"]["median"] <= last["reaction_s"]["max"] < 30  # tick to ACCEPTED, wall s
    assert last["n"] == 1 and last["succeeded"] == 1 and last["jammed"] == 0, r.stdout  # scenario 0 of seed 1: one 22 m jammer
    assert last["worst_clearance_m"] > 0
    # against the known-jammer optimum: at least it (nobody beats perfect knowledge), not a wander
    assert 1.0 <= last["path_ratio"] <= last["path_ratio_worst"] < 2.0
    assert last["time_ratio"] >= 1.0
    assert lines[-2].startswith("succeeded 1/1")
    assert (tmp_path / "sweep").is_dir() and list((tmp_path / "sweep").rglob("report.json"))  # the runs are kept


def test_sweep_bad_n_is_exit_2() -> None:
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "0"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--n" in r.stderr


def test_sweep_out_pointing_at_a_file_is_one_line_exit_2(tmp_path: Path) -> None:
    """Issue 18: it failed every run and exited 0."""
    f = tmp_path / "a-file"
    f.write_text("x")
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "1", "--out", str(f)],
                       cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [f"antijam sweep: error: --out: {f} is a file, not a folder"]


def test_totals_pool_over_every_vehicle_of_every_flight() -> None:
    a = {"ok": True, "clearance": 3.0, "ratio": 1.1, "worst": 1.2, "jammed": 0, "flown_m": 660.0, "optimum_m": 600.0,
         "time_s": 70.0, "optimum_s": 60.0}
    b = {"ok": False, "clearance": None, "ratio": None, "worst": None, "jammed": 0, "flown_m": 0.0, "optimum_m": 0.0,
         "time_s": 0.0, "optimum_s": 0.0}
    c = {**a, "clearance": 1.5, "worst": 1.3, "jammed": 1, "flown_m": 300.0, "optimum_m": 200.0, "time_s": 50.0, "optimum_s": 40.0}
    a, c = {**a, "separation": 4.0}, {**c, "separation": 7.5}  # b flew nothing: no separation
    t = totals(3, [a, b, c])
    assert t == {"n": 3, "succeeded": 2, "jammed": 1, "worst_clearance_m": 1.5, "worst_separation_m": 4.0,
                 "path_ratio": round(960 / 800, 4),
                 "path_ratio_worst": 1.3, "time_ratio": round(120 / 100, 4),
                 "reaction_s": {"median": None, "max": None}}


def test_sweep_bad_margin_is_exit_2() -> None:
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "1", "--margin", "9"], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "--margin" in r.stderr


def test_sinr_worlds_follow_their_documented_ranges_with_jam_p_off_and_the_cruise_asked() -> None:
    from gcs.cli.sweep_worlds import CLEAR_OF_DISC_M, width_for_span
    from models.world.field import SinrField, make_field

    for i in range(6):
        sc = scenario_for(3, i, "sinr", False, 10.0)
        assert sc == scenario_for(3, i, "sinr", False, 10.0)  # reproducible
        assert sc.radio.report_jam_p is False and sc.swarm.speed_mps == 10.0
        link = sc.world.link
        assert 2.0 <= link.path_loss_exp <= 3.0
        first = sc.jammers[0]
        assert width_for_span(first.r50_m, 15.0, link.path_loss_exp) - 0.01 <= link.width_db
        assert link.width_db <= width_for_span(first.r50_m, 25.0, link.path_loss_exp) + 0.01
        for j in sc.jammers:
            assert j.model == "sinr" and 15.0 <= j.r50_m <= 35.0
            assert 0.0 <= j.shadow_sigma_db <= 3.0 and 20.0 <= j.shadow_corr_m <= 60.0
        f = make_field(sc)
        assert isinstance(f, SinrField)
        for x, y, r in f.discs():
            for p in ((sc.swarm.start.x, sc.swarm.start.y), (sc.target.x, sc.target.y)):
                assert np.hypot(p[0] - x, p[1] - y) >= r + CLEAR_OF_DISC_M
    paper = scenario_for(3, 0)
    assert paper.radio.report_jam_p is True and all(j.model == "paper" for j in paper.jammers)
    assert scenario_for(3, 0, "paper", True, None) == paper  # the flags' defaults are today's sweep


def test_sweep_bad_cruise_and_world_are_exit_2() -> None:
    for args, flag in ((["--cruise-mps", "0"], "--cruise-mps"), (["--world", "laser"], "--world")):
        r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "1", *args], cwd=ROOT, capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 2 and flag in r.stderr, r.stderr


def test_sigterm_ends_the_flight_in_progress_and_leaves_no_stub_running(tmp_path: Path) -> None:
    """SIGTERM mid-flight: the flight ends at its next tick with its stub stopped, no flight begins, the totals
    of those flown are printed and the sweep exits 130 (before, SIGTERM left the stub flying on its own)."""
    out = tmp_path / "sweep"
    proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "sweep", "--n", "3", "--parallel", "1", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        log = out / "run-000" / "gcs.log"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "found vehicle" not in (log.read_text() if log.exists() else ""):
            assert proc.poll() is None, proc.communicate()[1][-2000:]
            time.sleep(0.2)
        stubs = children(proc.pid)
        assert stubs, "the flight's stub is not a child of the sweep"
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr[-2000:]
    assert "interrupted after 0 of 3 flights" in stdout and "succeeded 0/0" in stdout, stdout
    assert not (out / "run-001").exists()  # no flight began after it
    deadline = time.monotonic() + 10
    while any(alive(p) for p in stubs) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(p) for p in stubs), "the stub outlived the sweep"  # its stub stopped with it
    assert json.loads((out / "run-000" / "report.json").read_text())["interrupted"] is True
