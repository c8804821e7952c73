"""The report's known-jammer optimum in a world that is not the paper's: it goes round the
discs the truth file gives (for a sinr jammer the disc enclosing its whole true zone), and
an older truth file without ``discs`` still reads each jammer's r_tau."""
from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.app.report import GcsRecord, build_report
from gcs.control.optimum import optimum_length_m
from models.world import sinr
from models.world.field import SinrField
from models.world.sinr import LinkBudget, SinrJammer
from sitl_stub.truth import TruthRecorder
from sitl_stub.world import World


class _Ap:
    mission_done, mode, armed = True, 3, True


def _truth_of_a_flight(law: SinrField) -> dict:
    w = World(np.array([[0.0, 0.0]]), law, 0.5, speed_mps=10.0)
    rec = TruthRecorder(w, law, 0.5, 20.0)
    w.powered[:] = True
    w.alt[:] = 20.0
    # round the zone well outside its enclosing disc: (0,0) -> (150, 90) -> (300, 0)
    t = 0.0
    for goal in ((150.0, 90.0), (300.0, 0.0)):
        w.set_goal(0, *goal, 20.0)
        for _ in range(800):
            t += 0.05
            w.step(0.05, t)
            rec.observe(w, t)
    return rec.document(w, [_Ap()], t)


def test_the_optimum_goes_round_the_sinr_zones_enclosing_disc() -> None:
    link = LinkBudget()
    law = SinrField([SinrJammer(150.0, 4.0, sinr.tx_for_r50(25.0, (150.0, 4.0), link), 2.0, 30.0)], link, 0.5, seed=2)
    truth = _truth_of_a_flight(law)
    (x, y, r), = law.discs()
    assert truth["discs"] == [[x, y, round(r, 3)]] and r > 25.0
    rec = GcsRecord(goals={1: (300.0, 0.0)})
    rep = build_report(truth, rec, 20.0, speed_mps=10.0)
    v = truth["vehicles"]["1"]
    want = optimum_length_m((0.0, 0.0), (v["x"], v["y"]), [(x, y, round(r, 3))])
    assert rep["path_optimum_m"]["1"] == pytest.approx(want, abs=0.01)
    assert want > math.dist((0.0, 0.0), (v["x"], v["y"])) + 1.0  # the disc is in the way
    assert rep["reached"] == [1] and rep["jammed"] == []
    assert rep["clearance_m"]["1"] == pytest.approx(v["min_clearance_m"], abs=1e-3) and v["min_clearance_m"] > 10.0
    assert 1.0 < rep["path_ratio"] < 1.5


def test_a_truth_file_without_discs_reads_each_jammers_r_tau() -> None:
    truth = {"vehicles": {"1": {"x": 300.0, "y": 0.0, "path_length_m": 320.0, "track": [[0.0, 0.0, 0.0]],
                                "min_clearance_m": 5.0}},
             "jammers": [{"x": 150.0, "y": 0.0, "A": 0.966, "r_tau_m": 20.0}]}
    rep = build_report(truth, GcsRecord(goals={1: (300.0, 0.0)}), 20.0)
    assert rep["path_optimum_m"]["1"] == pytest.approx(optimum_length_m((0, 0), (300, 0), [(150.0, 0.0, 20.0)]), abs=0.01)
    assert rep["min_separation_m"] is None and rep["separation"] is None  # an older file: not measured, not made up


def test_the_report_says_how_close_two_vehicles_came() -> None:
    truth = {"vehicles": {s: {"x": 300.0, "y": 0.0, "path_length_m": 300.0, "track": [[0.0, 0.0, 0.0]]} for s in ("1", "2")},
             "min_separation_m": 0.8, "separation": {"sysids": [1, 2], "t_s": 41.5}}
    rep = build_report(truth, GcsRecord(goals={1: (300.0, 0.0), 2: (300.0, 0.0)}), 20.0)
    assert rep["min_separation_m"] == 0.8 and rep["separation"] == {"sysids": [1, 2], "t_s": 41.5}
