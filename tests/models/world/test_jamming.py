"""The jamming model against hand-computed values (paper: P_tau = 0.5, k = 1)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from models.world.jamming import (
    Jammer,
    clearance,
    danger_radius,
    disruption,
    disruption_rate,
    is_jammed,
    strength_for_radius,
)


def test_paper_danger_radius_by_hand() -> None:
    # r_tau = ln(0.5) / ln(0.966) = -0.693147 / -0.034590 = 20.039 m
    assert danger_radius(0.966, 0.5, 1.0) == pytest.approx(20.039, abs=1e-3)
    assert strength_for_radius(20.0, 0.5) == pytest.approx(0.5 ** (1 / 20), rel=1e-12)
    assert danger_radius(strength_for_radius(24.0, 0.5), 0.5) == pytest.approx(24.0)


def test_disruption_by_hand() -> None:
    j = [Jammer(0.0, 0.0, 0.9)]
    # r = 5 (3-4-5 triangle): P = 0.9**5 = 0.59049
    assert disruption([[3.0, 4.0]], j)[0] == pytest.approx(0.59049)
    # k scales: 0.5 * 0.9**10 = 0.174339
    assert disruption([[10.0, 0.0]], [Jammer(0, 0, 0.9, k=0.5)])[0] == pytest.approx(0.5 * 0.9**10)


def test_at_danger_radius_p_equals_p_tau() -> None:
    j = Jammer(150.0, 4.0, 0.966)
    r = j.r_tau(0.5)
    p = disruption([[150.0 + r, 4.0]], [j])[0]
    assert p == pytest.approx(0.5, abs=1e-9)
    assert not is_jammed([[150.0 + r + 0.01, 4.0]], [j], 0.5)[0]
    assert is_jammed([[150.0 + r - 0.01, 4.0]], [j], 0.5)[0]


def test_two_jammers_combine_as_independent_events() -> None:
    js = [Jammer(0, 0, 0.9), Jammer(10, 0, 0.8)]
    # at (5, 0): P1 = 0.9**5 = 0.59049, P2 = 0.8**5 = 0.32768
    expected = 1 - (1 - 0.59049) * (1 - 0.32768)
    assert disruption([[5.0, 0.0]], js)[0] == pytest.approx(expected)


def test_vectorised_over_positions_shape() -> None:
    grid = np.stack(np.meshgrid(np.linspace(0, 300, 31), np.linspace(-50, 50, 11)), axis=-1)
    p = disruption(grid, [Jammer(150, 4, 0.966)])
    assert p.shape == (11, 31)
    assert np.all((p > 0) & (p < 1))
    # monotone in distance: the closest grid point has the largest P
    i = np.unravel_index(np.argmax(p), p.shape)
    assert tuple(grid[i]) == (150.0, 0.0)


@pytest.mark.parametrize("jammers", [[Jammer(50, 20, 0.95)], [Jammer(50, 20, 0.95), Jammer(-30, 5, 0.9)]])
def test_rate_matches_finite_difference(jammers: list[Jammer]) -> None:
    p0 = np.array([[10.0, -3.0], [80.0, 40.0]])
    v = np.array([[4.0, 1.5], [-2.0, -5.0]])
    h = 1e-5
    fd = (disruption(p0 + v * h, jammers) - disruption(p0 - v * h, jammers)) / (2 * h)
    np.testing.assert_allclose(disruption_rate(p0, v, jammers), fd, rtol=1e-5)


def test_rate_by_hand_head_on() -> None:
    # moving straight at the jammer at 5 m/s from r = 10: dP/dt = P ln(A) * (-5)
    a = 0.9
    rate = disruption_rate([[10.0, 0.0]], [[-5.0, 0.0]], [Jammer(0, 0, a)])[0]
    assert rate == pytest.approx(a**10 * math.log(a) * -5.0)
    assert rate > 0


def test_clearance_sign() -> None:
    j = [Jammer(0, 0, strength_for_radius(20.0, 0.5))]
    np.testing.assert_allclose(clearance([[30.0, 0.0], [0.0, 5.0]], j, 0.5), [10.0, -15.0])


def test_bad_strength_rejected() -> None:
    with pytest.raises(ValueError, match="A must be in"):
        disruption([[0.0, 0.0]], [Jammer(0, 0, 1.2)])
