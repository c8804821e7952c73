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
