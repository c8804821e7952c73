"""`antijam train --quick`: learns (validation loss well below the untrained one) and writes loadable weights."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import main
from models.estimator.gcn_estimator import GcnEstimator
from models.lab.training import TrainConfig, make_sets


def test_quick_training_learns_and_writes_loadable_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["train", "--quick", "--out", str(out), "--seed", "1"]) == 0
    meta = json.loads((out / "gcn.json").read_text())
    assert meta["final_val_loss"] < meta["untrained_val_loss"] - 1.0
    assert len(meta["history"]["val"]) == meta["epochs_run"] >= 2
    assert meta["git_commit"] and meta["normalisation"]["feature_version"] >= 1
    assert (out / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    err = capsys.readouterr().err
    assert "\r[" in err and "100.0%" in err  # the progress bar
    est = GcnEstimator.load(out)
    assert est.pos_cov_scale > 0 and est.r_var_scale > 0


def test_bad_arguments_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--samples", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--samples" in err


def test_training_sets_are_reproducible_and_mix_swarm_sizes() -> None:
    cfg = TrainConfig(samples=1000)
    (a_train, a_val), (b_train, _) = make_sets(cfg), make_sets(cfg)
    sizes = sorted({t.nodes.shape[1] for t in a_train})
    assert 6 in sizes and len(sizes) >= 3
    for a, b in zip(a_train, b_train):
        np.testing.assert_array_equal(a.nodes.numpy(), b.nodes.numpy())
    assert sum(len(t) for t in a_val) == pytest.approx(100, abs=5)
