"""The one-snapshot fast path: the numpy copy of the GCN, ``fit_one``, and
``SnapshotEstimator.estimate`` give what the torch / batched path gives."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from models.lab.dataset import FlightConfig, sample_snapshots
from models.estimator.features import build_features
from models.estimator.gcn import GcnConfig, JammerGcn
from models.estimator.gcn_estimator import GcnEstimator
from models.estimator.gcn_numpy import NumpyGcn, graph_one
from models.estimator.likelihood import NoiseModel, covariance, deviance, fit, objective
from models.estimator.single_fit import OneProblem, covariance_one, deviance_one, fit_one
from models.estimator.snapshot import Snapshot
from models.estimator.snapshot_estimator import SnapshotEstimator

FIXTURE = Path(__file__).parent / "fixtures" / "gcn_fixture.json"
NOISES = (NoiseModel("window", 20), NoiseModel("window", 100), NoiseModel("lognormal", 100, 0.1))


def _scene(n: int, seed: int, packets: int | None = 100, hover: bool = False) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-30, 30, (n, 2)) + rng.uniform(-500, 500, 2)
    vel = np.zeros((n, 2)) if hover else np.tile(rng.normal(0, 4, 2), (n, 1)) + rng.normal(0, 0.3, (n, 2))
    p = rng.uniform(0, 0.5, n) * (rng.uniform(size=n) > 0.3)
    if packets:
        p = np.round(p * packets) / packets
    return pos, vel, p, rng.normal(0, 0.05, n)


def _torch_raw(model: JammerGcn, pos, vel, p, dpdt, packets, comm) -> np.ndarray:
    g = build_features(pos[None], vel[None], p[None], dpdt[None], packets or 0, comm)
    with torch.inference_mode():
        out = model(*(torch.from_numpy(a) for a in (g.nodes, g.adjacency, g.mask, g.globals)))
    return out.double().numpy()[0]


@pytest.mark.parametrize("n", [1, 3, 6, 17])
@pytest.mark.parametrize("packets", [20, None])
def test_graph_one_builds_the_features_build_features_builds(n: int, packets: int | None) -> None:
    for seed, hover in ((n, False), (n + 50, True)):
        pos, vel, p, dpdt = _scene(n, seed, packets, hover)
        g = build_features(pos[None], vel[None], p[None], dpdt[None], packets or 0, 20.0)
        one = graph_one(pos, vel, p, dpdt, packets, 20.0)
        np.testing.assert_allclose(one.nodes, g.nodes[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(one.globals, g.globals[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(one.origin, g.frame.origin[0])
        np.testing.assert_allclose(one.rotation, g.frame.rotation[0], atol=1e-12)
        a = g.adjacency[0] + np.eye(n)
        d = 1.0 / np.sqrt(a.sum(axis=1))
        np.testing.assert_allclose(one.a_hat, d[:, None] * a * d[None, :], rtol=1e-12)


@pytest.mark.parametrize("cfg", [GcnConfig(), GcnConfig(readout="mean", residual=False, encoder=False, use_globals=False)])
@pytest.mark.parametrize("n", [1, 2, 6, 12, 40])
def test_numpy_forward_equals_torch_forward_on_random_graphs(cfg: GcnConfig, n: int) -> None:
    torch.manual_seed(n)
    model = JammerGcn(cfg).eval()
    net = NumpyGcn.from_torch(model)
    for seed in range(3):
        pos, vel, p, dpdt = _scene(n, 100 * n + seed, 100 if seed != 1 else None)
        want = _torch_raw(model, pos, vel, p, dpdt, 100 if seed != 1 else None, 20.0)
        got = net.forward(graph_one(pos, vel, p, dpdt, 100 if seed != 1 else None, 20.0))
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_shipped_numpy_network_reproduces_the_stored_fixture() -> None:
    shipped = GcnEstimator.load()
    fix = json.loads(FIXTURE.read_text())
    for case in fix["cases"]:
        args = [np.array(case[k], dtype=float) for k in ("positions", "velocities", "p", "dpdt")]
        out = shipped.estimate_one(*args, window_packets=case["window_packets"])
        got = [*out.xy, out.A, out.r_tau_m, out.r_tau_std_m, *np.ravel(out.cov_xy)]
        np.testing.assert_allclose(got, case["expected"], rtol=1e-4, atol=1e-4)
        assert out.informative == case["informative"]


@pytest.mark.parametrize("n", [6, 40])  # Python floats, numpy arrays
@pytest.mark.parametrize("noise", NOISES, ids=lambda n: f"{n.kind}{n.window_packets}")
def test_fit_one_takes_the_steps_fit_takes(noise: NoiseModel, n: int) -> None:
    rng = np.random.default_rng(7)
    cfg = FlightConfig(n_vehicles=n, formation="grid" if n > 6 else "triangle", noise_kind=noise.kind,
                       window_packets=noise.window_packets)
    ss = sample_snapshots(30, 3, cfg)
    for i in range(len(ss.p)):
        pos, pm = ss.positions[i], ss.p[i]
        w = noise.weights(pm)
        start = np.array([*(ss.jammer[i, :2] + rng.normal(0, 20, 2)), rng.uniform(-4, -1)])
        nll_b, grad_b, fish_b = objective(start[None, None], pos[None], pm[None], w[None], noise.objective, 0.9)
        nll_o, grad_o, fish_o = OneProblem(pos, pm, w, noise.objective, 0.9).evaluate(*start)
        np.testing.assert_allclose([nll_o, *grad_o], [nll_b[0], *grad_b[0]], rtol=1e-9, atol=1e-9)
        f = fish_b[0]
        np.testing.assert_allclose(fish_o, [f[0, 0], f[0, 1], f[0, 2], f[1, 1], f[1, 2], f[2, 2]], rtol=1e-9, atol=1e-12)
        th_b, n_b, f_b = fit(start[None, None], pos[None], pm[None], w[None], noise.objective, 1.0, iters=8)
        th_o, n_o, f_o = fit_one(start, pos, pm, w, noise.objective, 1.0, iters=8)
        ref = covariance(f_b)[0]
        sd = np.sqrt(np.diag(ref))  # compared in units of the standard deviations (ill-conditioned far away)
        np.testing.assert_allclose(th_o / sd, th_b[0, 0] / sd, rtol=0, atol=1e-8)
        np.testing.assert_allclose(th_o, th_b[0, 0], rtol=1e-7, atol=1e-8)
        assert n_o == pytest.approx(float(n_b[0]), rel=1e-10, abs=1e-10)
        np.testing.assert_allclose(covariance_one(f_o) / np.outer(sd, sd), ref / np.outer(sd, sd), atol=1e-6)
        dev = deviance(th_b, pos[None], pm[None], w[None], noise.objective)[0]
        assert deviance_one(n_o, pm, w, noise.objective) == pytest.approx(float(dev), rel=1e-8, abs=1e-8)


@pytest.mark.parametrize("noise", NOISES, ids=lambda n: f"{n.kind}{n.window_packets}")
def test_estimate_gives_the_batch_paths_answer(noise: NoiseModel) -> None:
    est = SnapshotEstimator()
    assert est.has_gcn
    ss = sample_snapshots(120, 5, FlightConfig(noise_kind=noise.kind, window_packets=noise.window_packets))
    silent = 0
    for i in range(len(ss.p)):
        s = ss.snapshot(i)
        fast, ref = est.estimate(s), est.estimate_batch([s])[0]
        assert fast.informative == ref.informative
        if not ref.informative:
            silent += 1
            assert fast.jammers == []
            continue
        a, b = fast.jammers[0], ref.jammers[0]
        sd = np.sqrt(np.diag(b.cov_xy))
        assert np.all(np.abs([a.x - b.x, a.y - b.y]) <= 1e-3 * sd + 1e-6)
        assert abs(a.r_tau_m - b.r_tau_m) <= 1e-3 * b.r_tau_std_m + 1e-6
        np.testing.assert_allclose(a.cov_xy, b.cov_xy, rtol=1e-3, atol=1e-6 * np.abs(b.cov_xy).max())
        assert a.r_tau_std_m == pytest.approx(b.r_tau_std_m, rel=1e-3)
    if noise.window_packets == 20:
        assert silent > 0  # the far cases with no loss at all were exercised


def test_estimate_of_odd_sizes_and_a_silent_swarm() -> None:
    est = SnapshotEstimator()
    for n in (1, 2, 10):
        pos, vel, p, dpdt = _scene(n, 11 * n, 100)
        p[0] = 0.3
        s = Snapshot(pos, vel, p, dpdt, window_packets=100)
        fast, ref = est.estimate(s), est.estimate_batch([s])[0]
        assert fast.informative and ref.informative
        assert fast.jammers[0].x == pytest.approx(ref.jammers[0].x, abs=1e-3 * np.sqrt(ref.jammers[0].cov_xy[0, 0]) + 1e-6)
    pos, vel, _, dpdt = _scene(6, 3, 20)
    assert est.estimate(Snapshot(pos, vel, np.zeros(6), dpdt, window_packets=20)).informative is False


def test_a_threshold_at_or_above_k_is_a_bad_line_not_a_crash() -> None:
    from gcs.cli.estimate import parse_line

    body = {"comm_range_m": 20, "k": 0.3, "p_tau": 0.5, "vehicles": [{"x": 0, "y": 0, "p": 0.1}, {"x": 9, "y": 2, "p": 0.2}]}
    with pytest.raises(ValueError, match=r"^p_tau: must be below k \(0.3\)$"):
        parse_line(json.dumps(body))
    pos, vel, p, dpdt = _scene(6, 4, 100)
    with np.errstate(divide="ignore", invalid="ignore"):  # the batch path's old answer: NaN strength, no exception
        SnapshotEstimator().estimate(Snapshot(pos, vel, p, dpdt, p_tau=0.5, k=0.5, window_packets=100))
