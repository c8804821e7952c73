"""The last check before a plan is sent: zones, geofence, finite values."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from gcs.control import planner
from gcs.control.planner import Zone
from gcs.control.safety import Geofence, check_plan

ZONE = Zone(150.0, 4.0, 25.0)


def test_a_planned_path_passes():
    s, g = np.array([0.0, 0.0]), np.array([300.0, 0.0])
    path = planner.plan(s[None], g[None], [ZONE])[0]
    assert check_plan(np.vstack([s, path]), [ZONE], Geofence(-10, 310, -60, 60)) == []


def test_leg_through_the_zone_is_named():
    reasons = check_plan(np.array([[0.0, 0.0], [300.0, 0.0]]), [ZONE], None)
    assert len(reasons) == 1
    assert "leg 0->1" in reasons[0] and "danger zone 0" in reasons[0]


def test_waypoint_inside_the_zone_is_named():
    reasons = check_plan(np.array([[0.0, 40.0], [150.0, 10.0], [300.0, 40.0]]), [ZONE], None)
    assert any("waypoint 1 (150.0, 10.0) is inside danger zone 0" in r for r in reasons)


def test_first_leg_may_lead_straight_out_of_a_zone_but_not_deeper_in():
    out = np.array([[150.0, -10.0], [150.0, -24.0], [300.0, -24.0]])
    assert check_plan(out, [ZONE], None) == []
    deeper = np.array([[150.0, -10.0], [150.0, 0.0], [150.0, 40.0]])
    assert check_plan(deeper, [ZONE], None) != []
    # later points get no such pass
    late = np.array([[0.0, -30.0], [150.0, -10.0], [150.0, -24.0]])
    assert any("waypoint 1" in r for r in check_plan(late, [ZONE], None))


def test_geofence_box_and_config_like_objects():
    path = np.array([[0.0, 0.0], [0.0, 80.0], [300.0, 80.0]])
    reasons = check_plan(path, [], Geofence(-10, 310, -60, 60))
    assert reasons == [
        "waypoint 1 (0.0, 80.0) is outside the geofence",
        "waypoint 2 (300.0, 80.0) is outside the geofence",
    ]
    cfg = SimpleNamespace(min_x=-10.0, max_x=310.0, min_y=-100.0, max_y=100.0, max_alt_m=120.0)
    assert check_plan(path, [], cfg) == []


def test_geofence_polygon_catches_a_leg_across_a_notch():
    # a U shape: the leg from one arm to the other leaves the fence across the notch
    u_shape = ((0, 0), (30, 0), (30, 30), (20, 30), (20, 10), (10, 10), (10, 30), (0, 30))
    fence = Geofence(polygon=u_shape)
    assert check_plan(np.array([[5.0, 5.0], [25.0, 5.0]]), [], fence) == []
    reasons = check_plan(np.array([[5.0, 25.0], [25.0, 25.0]]), [], fence)
    assert reasons == ["leg 0->1 leaves the geofence"]
    assert check_plan(np.array([[15.0, 20.0]]), [], fence) == ["waypoint 0 (15.0, 20.0) is outside the geofence"]


def test_not_finite_and_bad_shape():
    assert check_plan(np.array([[0.0, 0.0], [math.nan, 1.0]]), [ZONE], None) == ["waypoint 1 is not finite: [nan, 1.0]"]
    assert "expected an (M, 2)" in check_plan(np.zeros((3, 3)), [], None)[0]
    assert "expected an (M, 2)" in check_plan(np.zeros((0, 2)), [], None)[0]


def test_empty_geofence_is_refused():
    with pytest.raises(ValueError, match="empty"):
        Geofence(10, 0, 0, 10)


def test_a_vehicle_inside_overlapping_zones_is_planned_straight_out_of_them_all():
    """Sweep seed 2, scenario 2017: two tracks of one weak jammer, 17 m apart, and four
    vehicles inside both. The radial exit out of one ended deep in the other, every plan
    and every fallback failed this check, and the vehicles flew on into the jammer."""
    zones = [Zone(103.0, 124.0, 30.0), Zone(92.3, 110.9, 27.5)]
    here, goal = np.array([93.9, 115.5]), np.array([180.0, 280.0])
    path = planner.plan(here[None], goal[None], zones, clearance_m=6.0)[0]
    assert check_plan(np.vstack([here, path]), zones, None) == []
    out = path[0]  # the first waypoint: out of both zones
    assert all(math.dist(out, (z.x, z.y)) >= z.radius_m + 6.0 for z in zones)
    assert math.dist(out, here) < 40.0  # a straight way out, not round the far side
    hold = planner.nearest_safe_point(here, zones, 6.0)  # the fallback's place to hold at passes too
    assert check_plan(np.array([here, hold]), zones, None) == []


def test_a_first_leg_across_overlapping_zones_out_of_their_far_side_is_refused():
    zones = [Zone(0.0, 0.0, 30.0), Zone(20.0, 0.0, 30.0)]
    here = np.array([-25.0, 0.0])  # 5 m inside the union's west edge
    assert check_plan(np.array([here, [-40.0, 0.0]]), zones, None) == []  # out of the near side
    reasons = check_plan(np.array([here, [60.0, 0.0]]), zones, None)  # 85 m across both
    assert reasons and all("waypoint 0" in r or "leg 0->1" in r for r in reasons)
