"""The control logic without sockets: who gets a new mission, when, and which is urgent."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from gcs.control import planner, safety
from gcs.control.controller import ControlParams, Controller, VehicleView
from gcs.control.threats import safe_fallback
from models.estimator.snapshot import Snapshot
from tests.control.helpers import Fixed


def _views(pos: np.ndarray, ctl: Controller, p: float = 0.0) -> list[VehicleView]:
    return [VehicleView(i + 1, float(x), float(y), True, 1, False, ctl.versions.get(i + 1, 0), p) for i, (x, y) in enumerate(pos)]


def _snap(pos: np.ndarray, t: float) -> Snapshot:
    return Snapshot(pos, np.zeros_like(pos), np.zeros(len(pos)), np.zeros(len(pos)), 20.0, 0.5, 1.0, 100, t)


def _start(held: list[bool] | None = None, horizon_m: float | None = None) -> tuple[Controller, Fixed, np.ndarray]:
    """A controller that made its first plan; ``held``: the hold flag it reads (the mode keeper's);
    ``horizon_m``: its threat horizon (0: zones are acted on however far ahead they are)."""
    est = Fixed()
    flag = held if held is not None else [False]
    params = ControlParams(target=(300.0, 0.0))
    if horizon_m is not None:
        params = replace(params, threat_horizon_m=horizon_m)
    ctl = Controller(params, est, held=lambda: flag[0])
    pos = np.array([[0.0, -10.0], [0.0, 0.0], [0.0, 10.0]])
    d = ctl.tick(0.0, _snap(pos, 0.0), _views(pos, ctl), start=True)
    assert [len(r.waypoints) for r in d.uploads] == [1, 1, 1]  # no zone yet: straight to the slots
    assert not any(r.urgent for r in d.uploads)
    return ctl, est, pos


def test_a_zone_on_the_route_re_plans_only_the_vehicles_it_threatens_urgently():
    ctl, est, pos = _start()
    pos = pos + [100.0, 0.0]  # the swarm flew on; the zone is 50 m ahead
    est.set(150.0, 30.0)  # radius about 28 m: it reaches the northern vehicle's line only
    d = ctl.tick(20.0, _snap(pos, 20.0), _views(pos, ctl), start=False)
    assert d.replanned
    assert [r.sysid for r in d.uploads] == [3] and d.uploads[0].urgent
    assert not planner.path_threatened(pos[2], np.array(d.uploads[0].waypoints), ctl.zones)


def test_a_zone_that_moves_a_little_uploads_nothing_new():
    ctl, est, pos = _start(horizon_m=0.0)  # the zone 150 m ahead is acted on at once
    est.set(150.0, 0.0)
    d = ctl.tick(1.0, _snap(pos, 1.0), _views(pos, ctl), start=False)
    assert {r.sysid for r in d.uploads} == {1, 2, 3}
    for k, (dx, dy) in enumerate([(2.0, 1.0), (-1.0, 2.0), (1.0, -2.0)]):
        est.set(150.0 + dx, dy)
        t = 3.0 + 2.0 * k
        d = ctl.tick(t, _snap(pos, t), _views(pos, ctl), start=False)
        assert d.uploads == []


def test_a_slot_inside_a_zone_is_approached_to_its_edge_and_flown_to_once_the_zone_clears():
    ctl, est, pos = _start(horizon_m=0.0)  # the zone over the slot, 300 m ahead, is acted on at once
    est.set(290.0, 32.0, r_tau=28.0)  # covers the northern slot (28 m from it) with its core alone
    d = ctl.tick(1.0, _snap(pos, 1.0), _views(pos, ctl), start=False)
    cut = {r.sysid: r.waypoints[-1] for r in d.uploads}
    goal = ctl.goals[3]
    assert 3 in cut and math.dist(cut[3], goal) > 1.0  # stops short of its slot
    est.set(300.0, 400.0, r_tau=10.0)  # the estimate moves far away: the slot is clear
    for t in np.arange(2.0, 12.0, 0.5):  # the zone's median needs a few ticks to follow
        d = ctl.tick(float(t), _snap(pos, float(t)), _views(pos, ctl), start=False)
        if any(r.sysid == 3 for r in d.uploads):
            break
    mine = [r for r in d.uploads if r.sysid == 3]
    assert mine and math.dist(mine[0].waypoints[-1], goal) < 1e-6


def test_threat_check_is_per_vehicle_and_ignores_a_way_straight_out():
    ctl, est, pos = _start()
    est.set(150.0, 0.0)
    ctl.tick(1.0, _snap(pos, 1.0), _views(pos, ctl), start=False)
    views = _views(pos, ctl)
    assert ctl.threatened(views) == [False, False, False]
    inside = VehicleView(2, 150.0, 5.0, True, 1, False, 0)
    ctl.paths[2] = np.array([[150.0, 80.0], [300.0, 0.0]])  # straight out, then round
    ctl.versions[2] = 0
    assert ctl.threatened([inside]) == [False]
    ctl.paths[2] = np.array([[150.0, -80.0], [300.0, 0.0]])  # out through the centre
    assert ctl.threatened([inside]) == [True]


# ---- safety checks before any upload (issue 6 item 6) ------------------------------------

def test_a_plan_outside_the_geofence_is_not_sent_and_the_reason_is_an_alert():
    fence = safety.Geofence(x_min=-50.0, x_max=200.0, y_min=-50.0, y_max=50.0)
    ctl = Controller(ControlParams(target=(300.0, 0.0), geofence=fence), Fixed())
    pos = np.array([[0.0, -10.0], [0.0, 0.0], [0.0, 10.0]])
    d = ctl.tick(0.0, _snap(pos, 0.0), _views(pos, ctl), start=True)
    assert d.uploads == []
    refused = [a for a in d.alerts if a.startswith("plan for sysid ") and "not sent" in a]
    assert len(refused) == 3 and all("outside the geofence" in a for a in refused), d.alerts
    assert ctl.paths == {} and ctl.versions == {}


def test_a_threatened_vehicle_whose_new_plan_fails_flies_a_safe_fallback_not_the_flawed_plan():
    # the way round the zone leaves the fence's narrow corridor: that plan is refused, and
    # the vehicle, whose mission runs into the zone, is stopped where it is instead
    ctl, est, pos = _start()
    ctl.params = replace(ctl.params, geofence=safety.Geofence(x_min=-50.0, x_max=400.0, y_min=-15.0, y_max=15.0))
    pos = pos + [100.0, 0.0]
    est.set(150.0, 0.0, r_tau=15.0)
    d = ctl.tick(20.0, _snap(pos, 20.0), _views(pos, ctl), start=False)
    assert any("not sent" in a and "geofence" in a for a in d.alerts), d.alerts
    assert d.uploads, d.alerts
    for r in d.uploads:
        here = pos[r.sysid - 1]
        assert r.reason == "safe-stop" and r.urgent
        assert safety.check_plan(np.vstack([here, r.waypoints]), ctl.zones, ctl.params.geofence) == []


# ---- operator orders -----------------------------------------------------------------------

def test_retarget_gives_every_vehicle_a_slot_at_the_new_target_urgently_with_the_reason():
    ctl, est, pos = _start()
    pos = pos + [50.0, 0.0]
    ctl.retarget((100.0, 80.0), "operator")
    assert ctl.target == (100.0, 80.0)
    d = ctl.tick(10.0, _snap(pos, 10.0), _views(pos, ctl), start=False)
    assert sorted(r.sysid for r in d.uploads) == [1, 2, 3]
    assert all(r.reason == "operator" and r.urgent for r in d.uploads)
    ends = np.array([r.waypoints[-1] for r in d.uploads])
    assert np.allclose(ends.mean(axis=0), [100.0, 80.0], atol=1e-6)
    assert len({tuple(np.round(e, 3)) for e in ends}) == 3
    again = ctl.tick(11.0, _snap(pos, 11.0), _views(pos, ctl), start=False)
    assert again.uploads == []  # applied once


def test_abort_to_the_same_target_still_sends_everyone_a_mission():
    ctl, est, pos = _start()
    ctl.retarget((300.0, 0.0), "abort")  # the paths look the same: an operator order sends them anyway
    d = ctl.tick(1.0, _snap(pos, 1.0), _views(pos, ctl), start=False)
    assert sorted(r.sysid for r in d.uploads) == [1, 2, 3] and {r.reason for r in d.uploads} == {"abort"}


def test_hold_sends_nothing_even_under_threat_and_resume_re_plans_what_the_zones_threaten():
    held = [False]
    ctl, est, pos = _start(held)
    held[0] = True  # the mode keeper holds the swarm (gcs.fleet.modes)
    assert ctl.held
    pos = pos + [100.0, 0.0]
    est.set(150.0, 30.0)  # a new zone across the northern vehicle's line
    for t in (20.0, 21.0, 22.0):
        d = ctl.tick(t, _snap(pos, t), _views(pos, ctl), start=False)
        assert d.uploads == [] and d.zones  # still tracked
    held[0] = False  # resumed
    d = ctl.tick(23.0, _snap(pos, 23.0), _views(pos, ctl), start=False)
    assert [r.sysid for r in d.uploads] == [3] and d.uploads[0].urgent


def test_retarget_before_the_first_plan_moves_where_the_first_plan_goes():
    ctl = Controller(ControlParams(target=(300.0, 0.0)), Fixed())
    ctl.retarget((50.0, 50.0), "operator")
    pos = np.array([[0.0, -10.0], [0.0, 0.0], [0.0, 10.0]])
    d = ctl.tick(0.0, _snap(pos, 0.0), _views(pos, ctl), start=True)
    ends = np.array([r.waypoints[-1] for r in d.uploads])
    assert len(ends) == 3 and np.allclose(ends.mean(axis=0), [50.0, 50.0], atol=1e-6)


def test_no_safe_plan_holds_at_the_nearest_safe_point_and_the_alert_says_why():
    # inside two overlapping zones, deeper in the big one: straight out of it ends inside the
    # small one, so the old fallback gave up and left the vehicle on its mission into the zone
    zones = [planner.Zone(0.0, 0.0, 30.0), planner.Zone(30.0, 0.0, 20.0)]
    alerts: list[str] = []
    path, reason = safe_fallback(1, (16.0, 12.0), zones, 2.0, None, alerts, "its mission enters a zone")
    assert path is not None and reason == "safe-stop", alerts
    assert safety.check_plan(np.vstack([[16.0, 12.0], path]), zones) == []
    assert all(math.dist(path[0], (z.x, z.y)) > z.radius_m for z in zones)
    assert alerts == [f"sysid 1: no safe plan (its mission enters a zone): held at the nearest safe point "
                      f"({path[0, 0]:.1f}, {path[0, 1]:.1f}) instead"]


def test_no_safe_point_either_is_an_alert_with_the_reason_and_no_mission():
    # walled in by the geofence: nothing to hold at, and the alert says so and why
    fence = safety.Geofence(x_min=-1.0, x_max=1.0, y_min=-1.0, y_max=1.0)
    alerts: list[str] = []
    path, _ = safe_fallback(1, (0.0, 0.0), [planner.Zone(0.0, 0.0, 30.0)], 2.0, fence, alerts, "why")
    assert path is None
    assert len(alerts) == 1 and "no safe plan (why)" in alerts[0] and "outside the geofence" in alerts[0], alerts

