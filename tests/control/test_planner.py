"""The avoidance planner on the paper's scene and its variations: clearance, sides,
no crossings, near-optimal length, regrouping, several zones, stable re-planning."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from gcs.control import planner, slots
from gcs.control.planner import PlanError, Zone
from models.world import formation
from models.estimator.snapshot import JammerEstimate
from tests.control.helpers import crossing_pairs

TARGET = np.array([300.0, 0.0])
PAPER_ZONE = Zone(150.0, 4.0, 25.0)


def paper_swarm(n: int = 6, kind: str = "triangle") -> tuple[np.ndarray, np.ndarray]:
    """Positions at (0, 0) and their goals at the target, assigned by the planner."""
    pos = formation.slots(n, kind, 10.0)
    goals = TARGET + formation.slots(n, kind, 10.0)
    perm = slots.assign_slots(pos, TARGET, goals)
    return pos, goals[perm]


def dense(start: np.ndarray, path: np.ndarray, step_m: float = 0.25) -> np.ndarray:
    """Points every ``step_m`` along the polyline start -> path."""
    pts = np.vstack([start, path])
    out = [pts[:1]]
    for a, b in zip(pts[:-1], pts[1:]):
        k = max(2, int(np.linalg.norm(b - a) / step_m) + 1)
        out.append(a + np.linspace(0.0, 1.0, k)[1:, None] * (b - a))
    return np.vstack(out)


def min_clearance(start: np.ndarray, path: np.ndarray, zones: list[Zone]) -> float:
    pts = dense(start, path)
    return min(float(np.min(np.linalg.norm(pts - z.centre, axis=1))) - z.radius_m for z in zones)


def tangent_arc_optimum(s: np.ndarray, g: np.ndarray, c: np.ndarray, r: float, side: int) -> float:
    """Closed form: shortest path s -> g round a disc, passing on ``side`` (+1: disc on the left)."""
    ds, dg = np.linalg.norm(s - c), np.linalg.norm(g - c)
    ts, tg = math.sqrt(ds * ds - r * r), math.sqrt(dg * dg - r * r)
    a_s, a_g = math.atan2(*(s - c)[::-1]), math.atan2(*(g - c)[::-1])
    # tangent point angles: arriving/leaving with the disc on the chosen side
    phi_in = a_s + side * math.acos(r / ds)
    phi_out = a_g - side * math.acos(r / dg)
    arc = (side * (phi_out - phi_in)) % (2 * math.pi)
    return ts + tg + r * arc


# ---- the paper's scene -------------------------------------------------------------
@pytest.fixture(scope="module")
def paper():
    pos, goals = paper_swarm()
    paths = planner.plan(pos, goals, [PAPER_ZONE])
    return pos, goals, paths


def test_paper_scene_every_path_clears_the_zone(paper):
    pos, _, paths = paper
    for s, path in zip(pos, paths):
        assert min_clearance(s, path, [PAPER_ZONE]) > 0.0


def test_paper_scene_paths_end_at_the_slots_and_regroup_within_comm_range(paper):
    pos, goals, paths = paper
    ends = np.array([p[-1] for p in paths])
    assert np.allclose(ends, goals)
    assert np.allclose(np.sort(ends[:, 1]), np.sort((TARGET + formation.slots(6, "triangle", 10.0))[:, 1]))
    # the formation at the target is one connected communication graph
    d = np.linalg.norm(ends[:, None] - ends[None], axis=-1)
    reach = {0}
    for _ in range(6):
        reach |= {j for i in reach for j in range(6) if d[i, j] <= 20.0}
    assert reach == set(range(6))


def test_paper_scene_paths_do_not_cross(paper):
    pos, _, paths = paper
    assert crossing_pairs(pos, paths) == []


def test_paper_scene_swarm_splits_to_both_sides(paper):
    pos, _, paths = paper
    # which side of the zone each vehicle passes: its y where x is closest to the centre
    sides = []
    for s, path in zip(pos, paths):
        pts = dense(s, path)
        sides.append(np.sign(pts[np.argmin(np.abs(pts[:, 0] - PAPER_ZONE.x)), 1] - PAPER_ZONE.y))
    left = sum(1 for v in sides if v > 0)
    assert 2 <= left <= 4, sides
    # vehicles clearly left of the centre line go left, clearly right go right
    for s, side in zip(pos, sides):
        if s[1] - PAPER_ZONE.y > 5:
            assert side > 0
        if s[1] - PAPER_ZONE.y < -5:
            assert side < 0


def test_paper_scene_waypoints_are_few(paper):
    _, _, paths = paper
    assert all(2 <= len(p) <= 8 for p in paths), [len(p) for p in paths]


@pytest.mark.parametrize("y0", [0.0, 10.0, -12.0])
def test_single_vehicle_length_near_tangent_arc_optimum(y0):
    s, g = np.array([0.0, y0]), np.array([300.0, y0])
    clearance = 2.0
    path = planner.plan(s[None], g[None], [PAPER_ZONE], clearance_m=clearance)[0]
    side = 1 if PAPER_ZONE.y - y0 > 0 else -1  # passes with the centre on its left when below it
    r = PAPER_ZONE.radius_m
    best_planned = tangent_arc_optimum(s, g, PAPER_ZONE.centre, r + clearance, side)
    best_zone = min(tangent_arc_optimum(s, g, PAPER_ZONE.centre, r, o) for o in (1, -1))
    length = planner.path_length(s, path)
    assert best_planned <= length <= best_planned * 1.01
    assert length <= best_zone * 1.03
    assert min_clearance(s, path, [PAPER_ZONE]) >= clearance * 0.99


def test_zone_well_off_the_line_means_no_detour():
    pos, goals = paper_swarm()
    far = Zone(150.0, 80.0, 25.0)
    paths = planner.plan(pos, goals, [far])
    for path, g in zip(paths, goals):
        assert path.shape == (1, 2) and np.allclose(path[0], g)


def test_zone_on_the_line_makes_a_detour():
    s, g = np.array([[0.0, 0.0]]), np.array([[300.0, 0.0]])
    path = planner.plan(s, g, [Zone(150.0, 0.0, 25.0)])[0]
    assert len(path) > 1
    assert planner.path_length(s[0], path) > 300.0


def test_no_zones_fly_straight():
    pos, goals = paper_swarm()
    assert all(np.allclose(p, g[None]) for p, g in zip(planner.plan(pos, goals, []), goals))


# ---- several zones ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "zones",
    [
        [Zone(120.0, 4.0, 20.0), Zone(210.0, -6.0, 22.0)],  # two apart, both on the way
        [Zone(150.0, 4.0, 25.0), Zone(175.0, -12.0, 20.0)],  # overlapping
        [Zone(150.0, 0.0, 20.0), Zone(150.0, 30.0, 15.0), Zone(150.0, -32.0, 15.0)],  # a wall with gaps
    ],
    ids=["apart", "overlapping", "wall"],
)
def test_several_zones_all_clear_and_no_crossings(zones):
    pos, goals = paper_swarm()
    paths = planner.plan(pos, goals, zones)
    for s, path, g in zip(pos, paths, goals):
        assert min_clearance(s, path, zones) > 0.0
        assert np.allclose(path[-1], g)
    assert crossing_pairs(pos, paths) == []


def test_overlapping_zones_go_round_the_union_not_between():
    zones = [Zone(150.0, 10.0, 20.0), Zone(150.0, -10.0, 20.0)]  # the gap between is closed
    path = planner.plan(np.array([[0.0, 0.0]]), np.array([[300.0, 0.0]]), zones)[0]
    s = np.array([0.0, 0.0])
    assert min_clearance(s, path, zones) > 0.0
    pts = dense(s, path)
    assert np.max(np.abs(pts[:, 1])) > 30.0  # round the outside of the pair


# ---- inside a zone, goal inside a zone --------------------------------------------------
def test_vehicle_inside_a_zone_leaves_by_the_shortest_way_first():
    s = np.array([[150.0, -10.0]])  # 14 m below the centre of a 25 m zone
    path = planner.plan(s, TARGET[None], [PAPER_ZONE], clearance_m=2.0)[0]
    first = path[0]
    assert np.linalg.norm(first - PAPER_ZONE.centre) >= PAPER_ZONE.radius_m
    assert abs(first[0] - 150.0) < 1e-6 and first[1] < PAPER_ZONE.y  # straight down: radially out
    assert np.linalg.norm(first - s[0]) <= PAPER_ZONE.radius_m - 14.0 + 2.0 + 0.5
    assert min_clearance(first, path[1:], [PAPER_ZONE]) > 0.0


def test_goal_inside_a_zone_is_a_plan_error_naming_it():
    with pytest.raises(PlanError, match=r"vehicle 0: goal .* inside zone 0"):
        planner.plan(np.array([[0.0, 0.0]]), np.array([[150.0, 0.0]]), [PAPER_ZONE])
    safe = planner.nearest_safe_point([150.0, 0.0], [PAPER_ZONE])
    assert np.linalg.norm(safe - PAPER_ZONE.centre) > PAPER_ZONE.radius_m


def test_bad_input_is_a_plan_error():
    with pytest.raises(PlanError, match="positions"):
        planner.plan(np.zeros((3, 3)), np.zeros((3, 2)), [PAPER_ZONE])
    with pytest.raises(PlanError, match="goals"):
        planner.plan(np.zeros((2, 2)), np.array([[1.0, np.nan], [2.0, 2.0]]), [PAPER_ZONE])
    with pytest.raises(PlanError, match="zone 0"):
        planner.plan(np.zeros((1, 2)), np.ones((1, 2)), [Zone(0.0, 0.0, -1.0)])


# ---- many vehicles ----------------------------------------------------------------------
def test_fifty_vehicles_clear_and_arrive():
    pos, goals = paper_swarm(50, "grid")
    paths = planner.plan(pos, goals, [PAPER_ZONE])
    assert len(paths) == 50
    for s, path, g in zip(pos, paths, goals):
        assert min_clearance(s, path, [PAPER_ZONE]) > 0.0
        assert np.allclose(path[-1], g)


# ---- zones from estimates ---------------------------------------------------------------
def test_zone_from_estimate_grows_with_uncertainty_and_is_capped():
    sure = JammerEstimate(150.0, 4.0, 0.97, 22.0, cov_xy=np.eye(2) * 1.0, r_tau_std_m=0.5)
    z = planner.zone_from_estimate(sure)
    assert z.x == 150.0 and z.y == 4.0
    assert z.radius_m == pytest.approx(22.0 + 5.0 + 2.0 * math.hypot(1.0, 0.5))
    vague = JammerEstimate(150.0, 4.0, 0.97, 22.0, cov_xy=np.eye(2) * 100.0, r_tau_std_m=5.0)
    assert planner.zone_from_estimate(vague).radius_m > z.radius_m
    prior = JammerEstimate(150.0, 4.0, 0.97, 22.0)  # kilometres of std
    assert planner.zone_from_estimate(prior).radius_m == pytest.approx(22.0 + 5.0 + 40.0)
    assert planner.zone_from_estimate(sure, margin_m=1.0, sigma_margin=0.0).radius_m == pytest.approx(23.0)


# ---- judging and re-planning -------------------------------------------------------------
def test_path_threatened_and_length():
    s = np.array([0.0, 0.0])
    straight = np.array([[300.0, 0.0]])
    assert planner.path_threatened(s, straight, [PAPER_ZONE])
    assert not planner.path_threatened(s, straight, [Zone(150.0, 40.0, 25.0)])
    assert planner.path_length(s, np.array([[3.0, 4.0], [3.0, 0.0]])) == pytest.approx(9.0)


def test_needs_replan_when_the_zone_moves_onto_the_path():
    s, g = np.array([0.0, 0.0]), np.array([300.0, 0.0])
    path = planner.plan(s[None], g[None], [PAPER_ZONE])[0]
    assert not planner.needs_replan(s, path, [PAPER_ZONE], [PAPER_ZONE])
    moved = Zone(150.0, -20.0, 25.0)  # now across the detour below
    assert planner.needs_replan(s, path, [PAPER_ZONE], [moved])
    shrunk = Zone(150.0, 4.0, 10.0)  # detour now needlessly wide
    assert planner.needs_replan(s, path, [PAPER_ZONE], [shrunk])
    assert planner.needs_replan(s, path, [PAPER_ZONE], [])  # the zone it went round vanished
    assert not planner.needs_replan(s, path, [PAPER_ZONE], [PAPER_ZONE, Zone(400.0, 300.0, 10.0)])


@settings(max_examples=60, deadline=None)
@given(
    dx=st.floats(-1.0, 1.0),
    dy=st.floats(-1.0, 1.0),
    dr=st.floats(-0.9, 0.9),
)
def test_needs_replan_is_stable_under_jitter_below_tolerance(dx, dy, dr):
    tol = 2.0
    pos, goals = paper_swarm()
    paths = _paper_paths_cached(pos, goals)
    if math.hypot(dx, dy) + abs(dr) >= tol:
        return
    jittered = [Zone(PAPER_ZONE.x + dx, PAPER_ZONE.y + dy, PAPER_ZONE.radius_m + dr)]
    for s, path in zip(pos, paths):
        assert not planner.path_threatened(s, path, jittered)
        assert not planner.needs_replan(s, path, [PAPER_ZONE], jittered, tolerance_m=tol)


_CACHE: dict[str, list[np.ndarray]] = {}


def _paper_paths_cached(pos: np.ndarray, goals: np.ndarray) -> list[np.ndarray]:
    if "p" not in _CACHE:
        _CACHE["p"] = planner.plan(pos, goals, [PAPER_ZONE], clearance_m=2.0)
    return _CACHE["p"]


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(60.0, 240.0),
    y=st.floats(-40.0, 40.0),
    r=st.floats(5.0, 35.0),
)
def test_random_single_zone_paths_clear_and_end_at_goal(x, y, r):
    pos, goals = paper_swarm()
    zone = Zone(x, y, r)
    paths = planner.plan(pos, goals, [zone])
    for s, path, g in zip(pos, paths, goals):
        assert min_clearance(s, path, [zone]) > 0.0
        assert np.allclose(path[-1], g)


def test_files_of_vehicles_round_overlapping_zones():
    # a 3 x 3 grid has files of three (one behind another); they share a lane
    pos, goals = paper_swarm(9, "grid")
    zones = [Zone(150.0, 4.0, 25.0), Zone(170.0, -14.0, 18.0)]
    paths = planner.plan(pos, goals, zones)
    for s, path, g in zip(pos, paths, goals):
        assert min_clearance(s, path, zones) > 0.0
        assert np.allclose(path[-1], g)


@settings(max_examples=25, deadline=None)
@given(
    x1=st.floats(80.0, 220.0), y1=st.floats(-30.0, 30.0), r1=st.floats(8.0, 30.0),
    dx=st.floats(-60.0, 60.0), dy=st.floats(-60.0, 60.0), r2=st.floats(8.0, 30.0),
)
def test_random_two_zones_paths_clear_and_end_at_goal(x1, y1, r1, dx, dy, r2):
    pos, goals = paper_swarm()
    zones = [Zone(x1, y1, r1), Zone(x1 + dx, y1 + dy, r2)]
    ends = np.vstack([pos, goals])
    assume(all(np.min(np.linalg.norm(ends - z.centre, axis=1)) > z.radius_m + 1.0 for z in zones))  # starts and goals outside
    paths = planner.plan(pos, goals, zones)
    for s, path, g in zip(pos, paths, goals):
        assert min_clearance(s, path, zones) > 0.0
        assert np.allclose(path[-1], g)


def test_unsafe_goal_can_be_moved_to_the_nearest_safe_point_instead():
    path = planner.plan(np.array([[0.0, 0.0]]), np.array([[150.0, -10.0]]), [PAPER_ZONE], move_unsafe_goals=True)[0]
    end = path[-1]
    assert np.linalg.norm(end - PAPER_ZONE.centre) > PAPER_ZONE.radius_m
    assert abs(end[0] - 150.0) < 1e-6 and end[1] < -10.0  # straight out below
    assert min_clearance(np.array([0.0, 0.0]), path, [PAPER_ZONE]) > 0.0


def test_a_bunched_swarm_is_not_sent_round_the_far_side_to_remove_one_crossing_of_many():
    # issue 14: a swarm that had bunched up behind a wide zone (four crossing pairs among its
    # straight-ish paths) once had its southernmost vehicle sent 100 m round the far side of
    # the zone to make it three; a crossing now weighs CROSSING_COST_M of flight
    pos = np.array([[60.9, -27.2], [53.3, -34.0], [52.6, -27.5], [44.9, -39.4], [44.0, -29.1], [44.8, -24.9]])
    goals = np.array([[236.6, -23.3], [228.3, -28.8], [227.7, -18.8], [219.9, -34.3], [219.3, -24.3], [218.7, -14.4]])
    zone = Zone(110.8, -73.9, 58.7)
    paths = planner.plan(pos, goals, [zone], 20.0, clearance_m=6.0, arc_step_deg=40.0)
    for p0, g, path in zip(pos, goals, paths):
        assert not planner.path_threatened(p0, path, [zone])
        # every vehicle passes north of the zone, as its own straight line does
        assert all(w[1] > zone.y for w in path)
        assert planner.path_length(p0, path) < 1.25 * float(np.linalg.norm(g - p0))


def test_a_vehicle_keeps_the_side_it_goes_round_on_while_the_zone_stays_near_its_line():
    start, goal = np.array([[0.0, 0.0]]), np.array([[200.0, 0.0]])
    south = [np.array([[0.0, 0.0], [100.0, -45.0], [200.0, 0.0]])]  # flying round the south side now

    def passes_south(zone: Zone, ahead: list[np.ndarray] | None) -> bool:
        path = planner.plan(start, goal, [zone], ahead=ahead)[0]
        assert not planner.path_threatened(start[0], path, [zone])
        return bool(np.min(path[:, 1]) < -zone.radius_m + 5.0)

    moved = Zone(100.0, -5.0, 30.0)  # the estimate moved a little south of the line
    assert not passes_south(moved, None)  # a fresh plan goes north, the short way
    assert passes_south(moved, south)  # the vehicle on its way south keeps south: no flip-flop
    far = Zone(100.0, -20.0, 30.0)  # moved well across: the south side costs too much now
    assert not passes_south(far, south)


def test_a_pair_in_file_deep_on_one_side_of_a_zone_is_not_sent_round_the_far_side():
    """Two vehicles one behind the other, 60 m south of a 80 m zone's centre: going round
    the north side would cost one of them 130 m more than the south, more than the paths
    crossing on one side costs; both pass south (the rule that sent the follower of a pair
    to the other side flew it 437 m where 306 m would do)."""
    zone = Zone(150.0, 0.0, 80.0)
    pos = np.array([[0.0, -60.0], [-10.0, -60.0]])
    goals = np.array([[300.0, -60.0], [290.0, -60.0]])
    paths = planner.plan(pos, goals, [zone], clearance_m=6.0)
    for s, path in zip(pos, paths):
        assert np.all(path[:, 1] < 0.0)  # the south side
        assert planner.path_length(s, path) < 320.0
        assert not planner.path_threatened(s, path, [zone])
