"""Formation slots (gcs.control.slots): a first plan's assignment, a part's slots, the
formation read-back missions fit after a restart, and free slots for the vehicles left."""
from __future__ import annotations

import itertools
import math

import numpy as np

from gcs.control.controller import ControlParams
from gcs.control.planner import Zone
from gcs.control.slots import (assign_slots, fit_formation, formation_goals, free_goals, min_cost_assignment,
                               part_goals, settle_slots, snap)
from models.world import formation
from tests.control.helpers import crossing_pairs

TARGET = np.array([300.0, 0.0])


# ---- assignment ---------------------------------------------------------------------
def test_assign_slots_straight_paths_never_cross_even_when_shuffled():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-40, 40, size=(12, 2))
    slots = TARGET + formation.slots(12, "grid", 10.0)
    perm = assign_slots(pos, TARGET, slots)
    assert sorted(perm.tolist()) == list(range(12))
    goals = slots[perm]
    straight = [g[None] for g in goals]
    assert crossing_pairs(pos, straight) == []
    # and it is the cheapest: no swap of two vehicles shortens the total
    cost = lambda gs: float(np.sum(np.linalg.norm(gs - pos, axis=1)))  # noqa: E731
    base = cost(goals)
    for i in range(12):
        for j in range(i + 1, 12):
            sw = goals.copy()
            sw[[i, j]] = sw[[j, i]]
            assert cost(sw) >= base - 1e-9


def test_assign_slots_accepts_offsets_and_keeps_a_translated_formation():
    pos = formation.slots(6, "triangle", 10.0)
    perm = assign_slots(pos, TARGET, formation.slots(6, "triangle", 10.0))
    assert perm.tolist() == list(range(6))


def test_min_cost_assignment_is_the_cheapest_of_every_permutation():
    rng = np.random.default_rng(7)
    for n in (1, 2, 5, 6):
        cost = rng.uniform(0.0, 100.0, size=(n, n))
        perm = min_cost_assignment(cost)
        best = min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(n)))
        assert sorted(perm.tolist()) == list(range(n))
        assert math.isclose(sum(cost[i, perm[i]] for i in range(n)), best, rel_tol=1e-12)


# ---- one formation, however its slots are asked for ---------------------------------
def test_a_first_plan_a_whole_part_and_free_slots_build_the_same_formation():
    pos = [(0.0, 0.0), (0.0, 10.0), (5.0, -10.0)]
    target = (300.0, 20.0)
    first = formation_goals(pos, target, "triangle", 10.0)
    part = part_goals([(s, x, y) for s, (x, y) in enumerate(pos, start=1)], [], 3, target)
    free = free_goals({}, dict(enumerate(pos, start=1)), ControlParams(target=target))
    assert part is not None and sorted(first) == sorted(part.values()) == sorted(free.values())
    assert formation_goals([], target, "triangle", 10.0) == []


def test_parts_claim_distinct_slots_of_one_formation() -> None:
    start = {s: (float(-10 * (s - 1)), float(3 * s)) for s in range(1, 7)}
    a = [(s, *start[s]) for s in (1, 2, 3)]
    b = [(s, *start[s]) for s in (4, 5, 6)]
    assert part_goals(a, [], 6, (300.0, 0.0)) is None  # the other part is not heard yet
    ga = part_goals(a, b, 6, (300.0, 0.0))
    gb = part_goals(b, a, 6, (300.0, 0.0))
    assert ga is not None and gb is not None and sorted(ga) == [1, 2, 3] and sorted(gb) == [4, 5, 6]
    slots = np.array(list(ga.values()) + list(gb.values()))
    d = np.linalg.norm(slots[:, None] - slots[None], axis=-1)
    assert d[~np.eye(6, dtype=bool)].min() > 9.0  # six distinct slots, spacing 10 m
    assert np.allclose(slots.mean(axis=0), (300.0, 0.0))


# ---- after a restart ----------------------------------------------------------------
def test_free_goals_fill_the_formation_the_others_fly_to() -> None:
    params = ControlParams(target=(300.0, 20.0), formation="triangle", spacing_m=10.0)
    slots = np.array(params.target) + formation.slots(6, "triangle", 10.0, 0.37)
    taken = {s: (float(slots[s - 1][0]), float(slots[s - 1][1])) for s in (1, 2, 4, 5, 6)}
    got = free_goals(taken, {3: (0.0, 0.0)}, params)
    assert math.dist(got[3], tuple(slots[2])) < 0.5, (got, slots[2])


def test_ends_on_the_configured_formation_fit_it_and_a_moved_target_is_found():
    here = np.array((300.0, 20.0)) + formation.slots(6, "triangle", 10.0, 0.37)
    fit = fit_formation(here[[0, 1, 3, 4]], 6, "triangle", 10.0, (300.0, 20.0))
    assert fit.configured and fit.inliers == 4 and abs(fit.heading - 0.37) < math.radians(0.5)
    moved = np.array((120.0, 150.0)) + formation.slots(6, "triangle", 10.0, 1.1)
    fit = fit_formation(moved[:4], 6, "triangle", 10.0, (300.0, 20.0))
    assert not fit.configured and fit.inliers == 4 and math.dist(fit.target, (120.0, 150.0)) < 0.5


def test_snap_gives_distinct_slots_and_refuses_an_end_far_from_every_slot():
    slots = np.array((300.0, 0.0)) + formation.slots(6, "triangle", 10.0)
    ends = np.vstack([slots[1] + 0.2, slots[1] - 0.3, [[1000.0, 1000.0]]])
    got = snap(ends, slots)
    assert got[0] == 1 and got[1] is not None and got[1] != 1 and got[2] is None


def test_settle_slots_keeps_missions_on_a_slot_and_says_why_it_refuses_the_others():
    params = ControlParams(target=(300.0, 20.0))
    slots = np.array(params.target) + formation.slots(6, "triangle", 10.0, 0.37)
    paths = {1: slots[[0]], 2: np.array([[150.0, 22.0], slots[1]]), 3: np.array([[5000.0, 0.0]])}
    kept, refused, target = settle_slots(paths, {2: ((0.0, 20.0), 1)}, 6, params, [Zone(150.0, 20.0, 5.0)])
    assert target is None and sorted(kept) == [1] and math.dist(kept[1], tuple(slots[0])) < 0.5
    assert "fails the safety checks" in refused[2] and "not ours" in refused[3]
    kept, refused, _ = settle_slots(paths, {2: ((0.0, 20.0), 1)}, 6, params, [])
    assert sorted(kept) == [1, 2] and sorted(refused) == [3] and math.dist(kept[2], tuple(slots[1])) < 0.5
    assert settle_slots({}, {}, 6, params, []) == ({}, {}, None)
