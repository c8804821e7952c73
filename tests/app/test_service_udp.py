"""The GCS service against the stub process over real UDP: avoidance off must lose a vehicle."""
from __future__ import annotations

from pathlib import Path

from gcs.app.run import fly
from models.world.scenario import Scenario


def test_without_avoidance_the_paper_swarm_flies_into_the_jammer(tmp_path: Path) -> None:
    # straight at 5 m/s from take-off (~20 s) the swarm is at the jammer by ~50 s; the stub's
    # clock also runs while the GCS loads its estimator (up to ~3 wall s, 90 s at x30), so
    # give the flight 300 simulated seconds: it ends earlier, once every vehicle is done
    # (arrived, or lost: a jammed vehicle is silent, lost after 1 wall s here, not 3)
    res = fly(Scenario(duration_s=300), tmp_path, speed=30.0, avoidance=False, config={"heartbeat_timeout_s": 1.0})
    rep = res.report
    assert len(rep["jammed"]) >= 1, rep
    assert rep["min_clearance_m"] < 0
    # the jammed vehicles went silent and were reported lost, not counted as arrived
    assert not set(rep["jammed"]) & set(rep["reached"])
