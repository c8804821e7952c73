"""Sides and lanes round a zone cluster (gcs.control.lanes): the swarm splits by the side
each vehicle is on, vehicles on one side keep nested lanes, a flip changes one's side."""
from __future__ import annotations

import math

import numpy as np

from gcs.control import lanes

ZONE = (np.array([[100.0, 0.0]]), np.array([20.0]))


def _scene(ys: list[float], clearance_m: float = 2.0, lane_m: float = 4.0, goal_x: float = 200.0) -> lanes.Scene:
    """Vehicles at x = 0 flying straight east to ``goal_x``, one zone of 20 m at (100, 0)."""
    p = np.array([[0.0, y] for y in ys])
    centres, radii = ZONE
    return lanes.Scene(positions=p, starts=p, goals=p + [goal_x, 0.0], exits=[[] for _ in ys], centres=centres,
                       radii=radii, clusters=lanes.clusters(centres, radii), clearance_m=clearance_m, lane_m=lane_m,
                       step_rad=math.radians(20.0))


def test_overlapping_zones_form_one_cluster_transitively():
    centres = np.array([[0.0, 0.0], [30.0, 0.0], [60.0, 0.0], [200.0, 0.0]])
    assert lanes.clusters(centres, np.array([20.0, 20.0, 20.0, 5.0])) == [[0, 1, 2], [3]]


def test_vehicles_pass_a_zone_on_the_side_they_are_on():
    orient, plan_r, detours = lanes.sides_and_lanes(_scene([5.0, -5.0, 40.0]))
    # north of the centre line: clockwise (the zone on its right), south: counter-clockwise
    assert orient[:, 0].tolist() == [-1, 1, -1]
    assert plan_r[:2, 0].tolist() == [22.0, 22.0]  # each innermost on its side: radius + clearance
    assert detours == {0: {0, 1}}  # the one 40 m off the line is not pushed out


def test_vehicles_on_one_side_keep_nested_lanes_inside_out():
    orient, plan_r, detours = lanes.sides_and_lanes(_scene([2.0, 8.0, 14.0]))
    assert orient[:, 0].tolist() == [-1, -1, -1]
    assert plan_r[:, 0].tolist() == [22.0, 26.0, 30.0]  # one lane (4 m) further out each
    assert detours == {0: {0, 1, 2}}


def test_a_flip_sends_a_vehicle_to_the_other_side_innermost():
    orient, plan_r, _ = lanes.sides_and_lanes(_scene([5.0, -5.0]), flips=frozenset({(0, 0)}))
    assert orient[:, 0].tolist() == [1, 1]
    assert plan_r[:, 0].tolist() == [22.0, 26.0]  # it crosses the centre line: the inner lane


def test_a_goal_near_the_zone_shrinks_the_planning_circle_to_leave_it_outside():
    _, plan_r, _ = lanes.sides_and_lanes(_scene([0.0], goal_x=79.0))  # the goal 21 m from the centre
    assert 20.0 < plan_r[0, 0] <= 21.0 - lanes.MIN_STANDOFF_M + 1e-9
