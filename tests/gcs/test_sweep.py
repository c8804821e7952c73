"""``antijam sweep``: a small seeded sweep end to end, and its bad input."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from gcs.commands.sweep import random_scenario

ROOT = Path(__file__).resolve().parents[2]


def test_random_scenarios_are_seeded_and_keep_start_and_target_clear() -> None:
    a = [random_scenario(np.random.default_rng(3), i) for i in range(1)]
    b = [random_scenario(np.random.default_rng(3), i) for i in range(1)]
    assert a == b
    rng = np.random.default_rng(5)
    for i in range(50):
        sc = random_scenario(rng, i)
        for j in sc.jammer_list():
            r = j.r_tau(sc.world.p_tau)
            assert np.hypot(j.x - sc.swarm.start.x, j.y - sc.swarm.start.y) > r + 30
            assert np.hypot(j.x - sc.target.x, j.y - sc.target.y) > r + 30


def test_small_sweep_prints_totals_as_json(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "1", "--seed", "4", "--speed", "10", "--parallel", "1", "--json"],
                       cwd=ROOT, capture_output=True, text=True, timeout=200)
    assert r.returncode == 0, r.stderr[-2000:]
    last = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(last) == {"n", "succeeded", "worst_clearance_m", "mean_path_ratio"}
    assert last["n"] == 1 and 0 <= last["succeeded"] <= 1
    assert last["mean_path_ratio"] is not None and last["mean_path_ratio"] > 0.5


def test_sweep_bad_n_is_exit_2() -> None:
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "sweep", "--n", "0"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--n" in r.stderr
