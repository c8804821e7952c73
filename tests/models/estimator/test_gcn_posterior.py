"""The snapshot posterior (``models.estimator.gcn_posterior``): a badly wrong prior does not
make it worse than the likelihood alone, and the vehicles' order does not matter."""
from __future__ import annotations

import numpy as np

from models.estimator.gcn_posterior import conflict_d2, mixture, prior_weight
from models.estimator.likelihood import NoiseModel, s_from_r_tau
from models.estimator.snapshot import Snapshot
from models.estimator.snapshot_estimator import SnapshotEstimator
from models.estimator.single_fit import covariance_one, fit_one
from models.lab.dataset import FlightConfig, sample_snapshots


def _hand_made(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Six vehicles 35 m from a jammer of r_tau 20 m, log-normal 10% P."""
    pos = np.array([[0, 0], [12, 0], [6, 10], [0, 20], [12, 20], [24, 10]], float)
    truth = np.array([50.0, 30.0, float(s_from_r_tau(20.0, 0.5, 1.0))])
    r = np.linalg.norm(pos - truth[:2], axis=1)
    pm = np.exp(-np.exp(truth[2]) * r) * np.exp(rng.normal(0, 0.1, 6))
    return pos, pm, truth


def test_a_badly_wrong_prior_is_never_worse_than_the_likelihood_alone() -> None:
    noise = NoiseModel("lognormal", 100, 0.1)
    rng = np.random.default_rng(4)
    for _ in range(20):
        pos, pm, truth = _hand_made(rng)
        th_ml, _, fisher = fit_one(truth, pos, pm, noise.weights(pm), noise.objective, iters=30)
        cov_ml = covariance_one(fisher)
        wrong = np.array([-300.0, 250.0, float(s_from_r_tau(8.0, 0.5, 1.0))])  # far off, a weak jammer
        cov_p = np.diag([25.0, 25.0, 0.01])  # and sure of it
        d2 = conflict_d2(th_ml[None], cov_ml[None], wrong[None], cov_p[None])
        w = prior_weight(d2)
        assert w[0] < 1e-6  # the conflict is seen
        theta, cov = mixture(w, wrong[None], cov_p[None], th_ml[None], cov_ml[None])
        err_post = np.linalg.norm(theta[0, :2] - truth[:2])
        err_ml = np.linalg.norm(th_ml[:2] - truth[:2])
        assert err_post <= err_ml + 1e-6
        assert np.linalg.det(cov[0, :2, :2]) >= np.linalg.det(cov_ml[:2, :2]) * (1 - 1e-9)


def test_the_estimator_falls_back_on_the_likelihood_when_its_prior_is_wrong() -> None:
    est = SnapshotEstimator()
    assert est.has_gcn
    noise = NoiseModel("lognormal", 100, 0.1)
    ss = sample_snapshots(200, 91, FlightConfig(noise_kind="lognormal", n_vehicles=8, formation="line", spacing_m=(18.0, 26.0)))
    parts = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise)
    theta, stated = parts.combine(noise)
    near = ss.distance_m < 60
    err = lambda th: np.median(np.linalg.norm(th[near, :2] - ss.jammer[near, :2], axis=1))  # noqa: E731
    assert err(theta) <= 1.5 * err(parts.th_ml)  # the GCN alone is ~10x worse on these swarms
    # where the prior is dropped, so is its learned scale: the region is the likelihood's own
    dropped = parts.w < 1e-6
    assert dropped.sum() > 20
    _, _, ridge, mirror = parts.raw()
    own = parts.cov_ml + ridge + mirror
    np.testing.assert_allclose(stated[dropped], own[dropped], rtol=1e-5)


def test_shuffling_the_vehicles_leaves_the_estimate_unchanged() -> None:
    est = SnapshotEstimator()
    ss = sample_snapshots(30, 17, FlightConfig(noise_kind="window", window_packets=100))
    rng = np.random.default_rng(2)
    for i in range(len(ss)):
        s = ss.snapshot(i)
        if not np.any(s.p > 0):
            continue
        perm = rng.permutation(s.n)
        t = Snapshot(s.positions[perm], s.velocities[perm], s.p[perm], s.dpdt[perm], s.comm_range_m, s.p_tau, s.k,
                     s.window_packets)
        a, b = est.estimate(s).jammers[0], est.estimate(t).jammers[0]
        sd = np.sqrt(np.diag(a.cov_xy))
        assert np.all(np.abs([a.x - b.x, a.y - b.y]) <= 1e-4 * sd + 1e-6)
        assert abs(a.r_tau_m - b.r_tau_m) <= 1e-4 * a.r_tau_std_m + 1e-6
        np.testing.assert_allclose(a.cov_xy, b.cov_xy, rtol=1e-4, atol=1e-8 * np.abs(a.cov_xy).max())


def test_the_dispersion_widens_by_the_excess_scatter_only() -> None:
    from models.estimator.gcn_posterior import dispersion

    assert dispersion(np.array([2.0, 3.0]), 3).tolist() == [1.0, 1.0]  # the model holds: no widening
    phi = dispersion(np.array([30.0]), 3)[0]  # ten times the scatter the noise model allows
    assert phi > 10.0  # and more: three degrees of freedom estimate it loosely (F, not chi-square)
    assert dispersion(np.array([3000.0]), 300)[0] < phi


def test_shadowing_widens_the_stated_region() -> None:
    est = SnapshotEstimator()
    noise = NoiseModel("lognormal", 100, 0.1)
    plain = sample_snapshots(150, 93, FlightConfig(noise_kind="lognormal"))
    shadowed = sample_snapshots(150, 93, FlightConfig(noise_kind="lognormal", shadowing_log_std=0.3))
    area = []
    for ss in (plain, shadowed):
        parts = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise)
        _, cov = parts.combine(noise)
        area.append(np.median(np.sqrt(np.linalg.det(cov[:, :2, :2]))))
        assert np.median(parts.phi) >= 1.0
    assert area[1] > 3.0 * area[0]


def test_a_line_of_vehicles_cannot_tell_its_two_sides_apart() -> None:
    from models.estimator.gcn_posterior import mirror_image

    noise = NoiseModel("lognormal", 100, 0.1)
    pos = np.array([[[x, 0.0] for x in (0.0, 20.0, 40.0, 60.0, 80.0, 100.0, 120.0, 140.0)]])
    truth = np.array([[60.0, 35.0, float(s_from_r_tau(25.0, 0.5, 1.0))]])
    r = np.linalg.norm(pos[0] - truth[0, :2], axis=1)
    pm = np.exp(-np.exp(truth[0, 2]) * r)[None]
    d, p = mirror_image(truth, pos, pm, noise, 1.0, np.ones(1), lambda a, b: np.zeros(1))
    assert abs(p[0] - 0.5) < 1e-6 and np.allclose(truth[0, :2] + d[0, :2], [60.0, -35.0], atol=1e-6)
    tri = np.array([[[0, 0], [12, 0], [6, 10], [0, 20], [12, 20], [24, 10]]], float)
    r = np.linalg.norm(tri[0] - truth[0, :2], axis=1)
    _, p = mirror_image(truth, tri, np.exp(-np.exp(truth[0, 2]) * r)[None], noise, 1.0, np.ones(1), lambda a, b: np.zeros(1))
    assert p[0] < 1e-3  # a two-dimensional swarm can


def test_a_gcn_answer_at_the_top_of_its_training_range_is_not_trusted() -> None:
    from models.estimator.gcn_posterior import R_TAU_TRAINED_M, support_weight

    w = support_weight(np.array([15.0, 25.0, R_TAU_TRAINED_M]))
    assert w[0] > 0.999 and w[1] > 0.99 and w[2] < 0.01


def test_the_moved_region_holds_the_region_before_the_move() -> None:
    from models.estimator.gcn_posterior import CHI2_2_90, holding_both

    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 1.0, (50, 3, 3)) * [3.0, 3.0, 0.2]
    cov = a @ np.swapaxes(a, 1, 2) + 1e-3 * np.eye(3)
    shift = rng.normal(0.0, 1.0, (50, 3)) * [10.0, 10.0, 0.3]
    shift[0] = 0.0
    new = holding_both(cov, shift)
    np.testing.assert_array_equal(new[0], cov[0])  # no move, no change
    u = rng.normal(0.0, 1.0, (50, 200, 3))
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    edge = np.einsum("bij,bkj->bki", np.linalg.cholesky(cov), u) * np.sqrt(CHI2_2_90)  # the old region's boundary
    for centre in (np.zeros((50, 1, 3)), shift[:, None, :]):  # about the old answer, and the old region moved along
        d = edge + centre - shift[:, None, :]
        d2 = np.einsum("bki,bki->bk", d, np.linalg.solve(new[:, None], d[..., None])[..., 0])
        assert d2.max() <= CHI2_2_90 * (1 + 1e-9)


def test_the_near_blend_moves_near_answers_only_and_narrows_no_region() -> None:
    from models.estimator import region_scale
    from models.lab.crb import inside_region

    est = SnapshotEstimator()
    noise = NoiseModel("window", 20)
    key, blend = "window 20", region_scale.blend("window 20")
    assert blend is not None  # the shipped calibration blends near answers with windows of 20
    ss = sample_snapshots(300, 29, FlightConfig(noise_kind="window", window_packets=20))
    parts = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise)
    region_scale.BLEND_OVERRIDE = {}
    try:
        before = est.posterior_parts(ss.positions, ss.velocities, ss.p, ss.dpdt, noise)
    finally:
        region_scale.BLEND_OVERRIDE = None
    (th, cov), (th0, cov0) = parts.combine(noise), before.combine(noise)
    rho = np.linalg.norm(parts.th_ml[:, :2] - parts.centre, axis=1)
    far, near = rho > blend[1] + 12 * blend[2], (rho < blend[1] - 3 * blend[2]) & (parts.w > 0.9)
    assert near.sum() > 20 and far.sum() > 20
    np.testing.assert_allclose(th[far], th0[far], atol=1e-3)  # the gate there is below 1e-5
    np.testing.assert_allclose(cov[far], cov0[far], rtol=1e-3)
    assert np.median(np.linalg.norm(th[near, :2] - th0[near, :2], axis=1)) > 1.0
    inside0, inside = (inside_region(t[:, :2] - ss.jammer[:, :2], c[:, :2, :2]) for t, c in ((th0, cov0), (th, cov)))
    assert np.all(inside[inside0])  # every truth the region held before the move it still holds
    assert region_scale.blend(key) == blend
