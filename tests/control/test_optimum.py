"""The known-jammer optimum against hand-computed cases (docs/PATHS.md)."""
from __future__ import annotations

import math

import pytest

from gcs.control.optimum import optimum_length_m, pooled_ratio, worst_ratio


def test_a_disc_the_straight_line_misses_costs_nothing() -> None:
    assert optimum_length_m((0.0, 0.0), (300.0, 0.0), [(150.0, 30.0, 20.0)]) == pytest.approx(300.0)
    assert optimum_length_m((0.0, 0.0), (300.0, 0.0), []) == pytest.approx(300.0)


def test_one_disc_is_tangent_arc_tangent() -> None:
    d, r = 100.0, 20.0  # start and end 100 m either side of a 20 m disc
    beta = math.acos(r / d)  # the tangent point's angle from the line to the start
    want = 2.0 * math.sqrt(d * d - r * r) + r * (math.pi - 2.0 * beta)
    assert optimum_length_m((-d, 0.0), (d, 0.0), [(0.0, 0.0, r)]) == pytest.approx(want, rel=1e-6)
    # a disc a few metres off the line: still round it, on the near side (shorter)
    off = optimum_length_m((-d, 0.0), (d, 0.0), [(0.0, 4.0, r)])
    assert 2 * d < off < want


def test_two_discs_in_a_row_share_the_straight_line_between_them() -> None:
    d, a, r = 150.0, 50.0, 20.0  # discs at x = -50 and +50, the ends at -150 and +150
    q = d - a
    side = math.sqrt(q * q - r * r) + r * (math.pi / 2.0 - math.acos(r / q))
    assert optimum_length_m((-d, 0.0), (d, 0.0), [(-a, 0.0, r), (a, 0.0, r)]) == pytest.approx(2 * side + 2 * a, rel=1e-6)


def test_an_end_inside_a_disc_has_no_optimum() -> None:
    assert optimum_length_m((0.0, 0.0), (150.0, 5.0), [(150.0, 0.0, 20.0)]) is None


def test_the_swarm_ratio_is_pooled_and_the_worst_vehicle_is_its_own() -> None:
    flown = {1: 330.0, 2: 100.0, 3: 50.0}
    opt: dict[int, float | None] = {1: 300.0, 2: 100.0, 3: None}
    assert pooled_ratio(flown, opt) == pytest.approx(430.0 / 400.0)
    assert worst_ratio(flown, opt) == pytest.approx(1.1)
    assert pooled_ratio(flown, {3: None}) is None
