"""Swarm-graph features: relative frame, floors, adjacency; what the GCN can rely on."""
from __future__ import annotations

import numpy as np
import pytest

from models.lab.dataset import sample_snapshots
from models.estimator.features import (
    LENGTH_SCALE_M,
    NODE_FEATURES,
    GLOBAL_FEATURES,
    build_features,
    from_snapshots,
    p_floor,
    swarm_frame,
)
from models.estimator.snapshot import Snapshot


def _batch(n: int = 200, seed: int = 0):
    s = sample_snapshots(n, seed=seed)
    return s, build_features(s.positions, s.velocities, s.p, s.dpdt, s.window_packets, s.comm_range_m)


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_shapes_match_the_named_features() -> None:
    _, g = _batch(10)
    assert g.nodes.shape == (10, 6, len(NODE_FEATURES))
    assert g.globals.shape == (10, len(GLOBAL_FEATURES))
    assert g.adjacency.shape == (10, 6, 6) and g.mask.all()


def test_translating_the_whole_scene_changes_no_feature() -> None:
    s, g = _batch()
    shift = np.array([12345.0, -6789.0])
    g2 = build_features(s.positions + shift, s.velocities, s.p, s.dpdt, s.window_packets, s.comm_range_m)
    np.testing.assert_allclose(g2.nodes, g.nodes, atol=2e-5)
    np.testing.assert_allclose(g2.globals, g.globals, atol=2e-5)
    np.testing.assert_array_equal(g2.adjacency, g.adjacency)
    np.testing.assert_allclose(g2.frame.origin - shift, g.frame.origin, atol=1e-6)


def test_rotating_the_whole_scene_changes_no_feature_and_the_frame_maps_back() -> None:
    s, g = _batch()
    rot = _rot(1.234)
    g2 = build_features(s.positions @ rot.T, s.velocities @ rot.T, s.p, s.dpdt, s.window_packets, s.comm_range_m)
    np.testing.assert_allclose(g2.nodes, g.nodes, atol=2e-5)
    np.testing.assert_allclose(g2.globals, g.globals, atol=2e-5)
    jam_frame = g.frame.to_frame(s.jammer[:, :2])
    back, _ = g2.frame.to_world(jam_frame)
    np.testing.assert_allclose(back, s.jammer[:, :2] @ rot.T, atol=1e-6)


def test_frame_heading_follows_the_swarm_and_hovering_keeps_world_axes() -> None:
    pos = np.array([[[0.0, 0.0], [10.0, 0.0]]])
    f = swarm_frame(pos, np.array([[[0.0, 5.0], [0.0, 5.0]]]), np.ones((1, 2), bool))
    np.testing.assert_allclose(f.rotation[0] @ [1.0, 0.0], [0.0, 1.0], atol=1e-12)  # frame x = north
    np.testing.assert_allclose(f.origin[0], [5.0, 0.0])
    still = swarm_frame(pos, np.zeros((1, 2, 2)), np.ones((1, 2), bool))
    np.testing.assert_allclose(still.rotation[0], np.eye(2))


def test_window_with_no_loss_is_floored_and_flagged() -> None:
    assert p_floor(20) == pytest.approx(0.025) and p_floor(None) == pytest.approx(1e-9)
    pos = np.array([[[0.0, 0.0], [10.0, 0.0], [30.0, 0.0]]])
    vel = np.tile([4.0, 0.0], (1, 3, 1))
    g = build_features(pos, vel, np.array([[0.0, 0.05, 0.2]]), np.zeros((1, 3)), 20, 20.0)
    lnp = g.nodes[0, :, NODE_FEATURES.index("lnp")]
    np.testing.assert_allclose(lnp * 10.0, np.log([0.025, 0.05, 0.2]), rtol=1e-5)
    np.testing.assert_array_equal(g.nodes[0, :, NODE_FEATURES.index("no_loss")], [1, 0, 0])
    np.testing.assert_array_equal(g.adjacency[0], [[0, 1, 0], [1, 0, 1], [0, 1, 0]])  # 20 m apart: linked


def test_positions_are_relative_and_scaled() -> None:
    pos = np.array([[[100.0, 0.0], [200.0, 0.0]]])
    g = build_features(pos, np.tile([3.0, 0.0], (1, 2, 1)), np.full((1, 2), 0.1), np.zeros((1, 2)), 100, 20.0)
    np.testing.assert_allclose(g.nodes[0, :, 0], [-50.0 / LENGTH_SCALE_M, 50.0 / LENGTH_SCALE_M], rtol=1e-6)


def test_padding_a_batch_changes_nothing_for_the_real_vehicles() -> None:
    s = sample_snapshots(2, seed=1)
    small = Snapshot(s.positions[1, :3], s.velocities[1, :3], s.p[1, :3], s.dpdt[1, :3], window_packets=20)
    alone = from_snapshots([small])
    mixed = from_snapshots([s.snapshot(0), small])
    np.testing.assert_allclose(mixed.nodes[1, :3], alone.nodes[0], atol=1e-6)
    np.testing.assert_allclose(mixed.globals[1], alone.globals[0], atol=1e-6)
    assert not mixed.mask[1, 3:].any() and not mixed.nodes[1, 3:].any()


@pytest.mark.parametrize("n", [1, 6, 100])
def test_any_swarm_size_gives_finite_features(n: int) -> None:
    rng = np.random.default_rng(n)
    pos = rng.uniform(-40, 40, size=(3, n, 2))
    g = build_features(pos, np.tile([5.0, 1.0], (3, n, 1)), rng.uniform(0, 0.3, (3, n)), rng.normal(0, 0.01, (3, n)), 100, 20.0)
    assert np.isfinite(g.nodes).all() and np.isfinite(g.globals).all()
    assert g.nodes.shape == (3, n, len(NODE_FEATURES))
