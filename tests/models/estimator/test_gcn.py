"""The GCN and the estimator around it: order of vehicles, any N, shipped weights vs a stored fixture."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from models.lab.dataset import sample_snapshots
from models.estimator.features import build_features
from models.estimator.gcn import GcnConfig, JammerGcn, normalized_adjacency, split
from models.estimator.gcn_estimator import GcnEstimator, WeightsMismatch
from models.estimator.snapshot import Snapshot

FIXTURE = Path(__file__).parent / "fixtures" / "gcn_fixture.json"


def _inputs(n: int, b: int = 4, seed: int = 0) -> tuple[torch.Tensor, ...]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-30, 30, size=(b, n, 2))
    g = build_features(pos, np.tile([5.0, 0.5], (b, n, 1)), rng.uniform(0, 0.4, (b, n)), rng.normal(0, 0.02, (b, n)), 100, 20.0)
    return tuple(torch.from_numpy(a) for a in (g.nodes, g.adjacency, g.mask, g.globals))


@pytest.fixture(scope="module")
def shipped() -> GcnEstimator:
    return GcnEstimator.load()


def test_normalized_adjacency_by_hand() -> None:
    adj = torch.tensor([[[0.0, 1.0], [1.0, 0.0]]])
    # A + I = all ones, degrees 2: D^-1/2 (A+I) D^-1/2 = 0.5 everywhere
    np.testing.assert_allclose(normalized_adjacency(adj, torch.ones(1, 2, dtype=torch.bool)).numpy(), 0.5)
    lone = normalized_adjacency(torch.zeros(1, 3, 3), torch.tensor([[True, True, False]]))
    np.testing.assert_allclose(lone.numpy()[0], np.diag([1.0, 1.0, 0.0]))


@pytest.mark.parametrize("cfg", [GcnConfig(), GcnConfig(readout="mean", residual=False, encoder=False, use_globals=False)])
def test_permuting_the_vehicles_changes_no_output(cfg: GcnConfig) -> None:
    torch.manual_seed(0)
    model = JammerGcn(cfg).eval()
    nodes, adj, mask, glob = _inputs(6)
    perm = torch.tensor([3, 0, 5, 1, 4, 2])
    with torch.no_grad():
        a = model(nodes, adj, mask, glob)
        b = model(nodes[:, perm], adj[:, perm][:, :, perm], mask[:, perm], glob)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("n", [1, 6, 100])
def test_any_swarm_size_runs_and_keeps_the_strength_in_range(n: int) -> None:
    model = JammerGcn(GcnConfig()).eval()
    with torch.no_grad():
        pred = split(model(*_inputs(n)))
    assert pred.mean.shape == (4, 2) and pred.cov.shape == (4, 2, 2)
    assert torch.isfinite(pred.mean).all() and (torch.linalg.eigvalsh(pred.cov) > 0).all()
    A = 0.5 ** (1.0 / pred.r_tau_m)
    assert ((A > 0) & (A < 1)).all()


def test_padding_does_not_change_the_answer() -> None:
    model = JammerGcn(GcnConfig()).eval()
    nodes, adj, mask, glob = _inputs(6, b=1)
    pad = lambda t, shape: torch.cat([t, torch.zeros(shape, dtype=t.dtype)], dim=1)  # noqa: E731
    nodes_p, mask_p = pad(nodes, (1, 3, nodes.shape[-1])), pad(mask, (1, 3))
    adj_p = torch.zeros(1, 9, 9)
    adj_p[:, :6, :6] = adj
    with torch.no_grad():
        torch.testing.assert_close(model(nodes, adj, mask, glob), model(nodes_p, adj_p, mask_p, glob), atol=1e-5, rtol=1e-5)


def test_shipped_weights_reproduce_the_stored_fixture(shipped: GcnEstimator) -> None:
    fix = json.loads(FIXTURE.read_text())
    snaps = [Snapshot(np.array(c["positions"]), np.array(c["velocities"]), np.array(c["p"]), np.array(c["dpdt"]),
                      window_packets=c["window_packets"]) for c in fix["cases"]]
    for case, est in zip(fix["cases"], shipped.estimate_batch(snaps)):
        j = est.jammers[0]
        got = [j.x, j.y, j.A, j.r_tau_m, j.r_tau_std_m, *np.ravel(j.cov_xy)]
        np.testing.assert_allclose(got, case["expected"], rtol=1e-4, atol=1e-4)
        assert est.informative == case["informative"]
    one = shipped.estimate(snaps[0]).jammers[0]
    np.testing.assert_allclose([one.x, one.y, one.r_tau_m], fix["cases"][0]["expected"][:2] + fix["cases"][0]["expected"][3:4], rtol=1e-4)


def test_shipped_estimator_is_order_invariant_and_rotates_with_the_world(shipped: GcnEstimator) -> None:
    s = sample_snapshots(8, seed=11)
    perm = np.random.default_rng(0).permutation(6)
    c, sn = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, -sn], [sn, c]])
    base = shipped.estimate_arrays(s.positions, s.velocities, s.p, s.dpdt, s.window_packets)
    permuted = shipped.estimate_arrays(s.positions[:, perm], s.velocities[:, perm], s.p[:, perm], s.dpdt[:, perm], s.window_packets)
    turned = shipped.estimate_arrays(s.positions @ rot.T, s.velocities @ rot.T, s.p, s.dpdt, s.window_packets)
    np.testing.assert_allclose(permuted.xy, base.xy, atol=1e-3)
    np.testing.assert_allclose(turned.xy, base.xy @ rot.T, atol=1e-2)
    np.testing.assert_allclose(turned.r_tau_m, base.r_tau_m, rtol=1e-4)


def test_shipped_estimator_runs_for_any_n_and_says_when_it_saw_no_loss(shipped: GcnEstimator) -> None:
    rng = np.random.default_rng(3)
    snaps = [Snapshot(rng.uniform(-50, 50, (n, 2)), np.tile([4.0, 0.0], (n, 1)), rng.uniform(0, 0.3, n),
                      np.zeros(n), window_packets=100) for n in (1, 6, 100)]
    silent = Snapshot(rng.uniform(-20, 20, (6, 2)), np.tile([4.0, 0.0], (6, 1)), np.zeros(6), np.zeros(6), window_packets=20)
    ests = shipped.estimate_batch([*snaps, silent])
    assert all(np.isfinite([e.jammers[0].x, e.jammers[0].y]).all() for e in ests)
    assert [e.informative for e in ests] == [True, True, True, False]
    loud = shipped.estimate(sample_snapshots(1, seed=0).snapshot(0))
    assert ests[-1].jammers[0].pos_std_m > 3 * loud.jammers[0].pos_std_m  # no loss: it says it does not know


def test_weights_for_another_feature_version_fail_with_one_line(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[3] / "models" / "weights"
    for name in ("gcn.pt", "gcn.json"):
        shutil.copy(src / name, tmp_path / name)
    meta = json.loads((tmp_path / "gcn.json").read_text())
    meta["normalisation"]["feature_version"] = 0
    (tmp_path / "gcn.json").write_text(json.dumps(meta))
    with pytest.raises(WeightsMismatch, match="feature version 0") as e:
        GcnEstimator.load(tmp_path)
    assert "\n" not in str(e.value)
    with pytest.raises(WeightsMismatch, match="needs gcn.pt"):
        GcnEstimator.load(tmp_path / "nowhere")


def make_fixture() -> None:
    """Regenerate the fixture from the shipped weights (run after retraining: python -m tests.models.estimator.test_gcn)."""
    s = sample_snapshots(5, seed=2024)
    snaps = [s.snapshot(i) for i in range(5)]
    snaps.append(Snapshot(s.positions[0, :3], s.velocities[0, :3], np.zeros(3), np.zeros(3), window_packets=20))
    ests = GcnEstimator.load().estimate_batch(snaps)
    cases = []
    for sn, e in zip(snaps, ests):
        j = e.jammers[0]
        cases.append({"positions": sn.positions.tolist(), "velocities": sn.velocities.tolist(), "p": sn.p.tolist(),
                      "dpdt": sn.dpdt.tolist(), "window_packets": sn.window_packets, "informative": e.informative,
                      "expected": [j.x, j.y, j.A, j.r_tau_m, j.r_tau_std_m, *np.ravel(j.cov_xy).tolist()]})
    FIXTURE.parent.mkdir(exist_ok=True)
    FIXTURE.write_text(json.dumps({"weights_commit": GcnEstimator.load().meta.get("git_commit"), "cases": cases}, indent=1))


if __name__ == "__main__":
    make_fixture()
