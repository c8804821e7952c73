"""Danger zones from estimates: robust to a wild tick, widened far away, clipped by measured P."""
from __future__ import annotations

import numpy as np

from gcs.control.zones import ZoneKeeper, ZoneParams, combined_r_tau
from models.world.jamming import Jammer, disruption, strength_for_radius
from models.estimator.snapshot import Estimate, JammerEstimate


def _est(x: float, y: float, r_tau: float = 20.0, std: float = 2.0) -> Estimate:
    return Estimate(jammers=[JammerEstimate(x, y, 0.966, r_tau, np.eye(2) * std**2, 0.5)], informative=True)


FAR = np.array([[-500.0, 0.0]])  # one vehicle far away: no clipping, a large distance floor
SAFE_P = np.array([0.0])


def test_one_wild_estimate_does_not_move_the_zone():
    k = ZoneKeeper(ZoneParams(far_share=0.0))
    for _ in range(4):
        z = k.update(_est(150.0, 4.0), FAR, SAFE_P)
    wild = k.update(_est(60.0, 100.0), FAR, SAFE_P)  # 130 m off, same stated std
    assert len(wild) == 1
    assert abs(wild[0].x - z[0].x) < 1.0 and abs(wild[0].y - z[0].y) < 1.0


def test_zone_is_r_tau_plus_margin_plus_uncertainty_and_grows_with_the_reaction_distance():
    k = ZoneKeeper(ZoneParams(margin_m=4.0, sigma_k=2.0, far_share=0.0, reaction_share=0.0, far_sigma_share=1.0))
    z = k.update(_est(150.0, 4.0, 20.0, 3.0), FAR, SAFE_P)[0]
    spread = np.hypot(3.0, 0.5)
    assert abs(z.radius_m - (20.0 + 4.0 + 2.0 * spread)) < 1e-6
    same = k.update(None, FAR, SAFE_P, extra_m=7.0)[0]  # reaction_share 0: not in the zone
    assert abs(same.radius_m - z.radius_m) < 1e-6
    k.params = ZoneParams(margin_m=4.0, sigma_k=2.0, far_share=0.0, far_sigma_share=1.0)
    grown = k.update(None, FAR, SAFE_P, extra_m=7.0)[0]
    assert abs(grown.radius_m - z.radius_m - 7.0) < 1e-6


def test_the_uncertainty_term_is_capped():
    k = ZoneKeeper(ZoneParams(margin_m=4.0, sigma_k=2.0, far_share=0.0, max_extra_m=20.0))
    z = k.update(_est(150.0, 4.0, 20.0, 30.0), FAR, SAFE_P)[0]
    assert abs(z.radius_m - (20.0 + 4.0 + 20.0)) < 1e-6 and abs(z.spread_m - 20.0) < 1e-6


def test_far_estimates_are_treated_as_less_certain():
    near, far = ZoneKeeper(ZoneParams(far_sigma_share=1.0)), ZoneKeeper(ZoneParams(far_sigma_share=1.0))
    zn = near.update(_est(150.0, 4.0), np.array([[100.0, 4.0]]), np.array([0.2]))[0]
    zf = far.update(_est(150.0, 4.0), np.array([[-150.0, 4.0]]), np.array([0.0]))[0]
    assert zf.radius_m > zn.radius_m + 20.0
    assert abs(zf.spread_m - ZoneParams().max_extra_m) < 1e-6  # as uncertain as a zone gets


def test_a_far_zone_takes_a_share_of_the_uncertainty_multiple_and_all_of_it_once_a_vehicle_is_near():
    q = ZoneParams(margin_m=4.0, sigma_k=2.0, far_share=0.0, far_sigma_share=0.5, near_m=20.0, far_m=60.0)
    spread = np.hypot(5.0, 0.5)

    def radius(x_vehicle: float) -> float:  # the vehicle on the x axis, the zone's core edge at 150 - 24
        return ZoneKeeper(q).update(_est(150.0, 0.0, 20.0, 5.0), np.array([[x_vehicle, 0.0]]), SAFE_P)[0].radius_m

    assert abs(radius(0.0) - (24.0 + 1.0 * spread)) < 1e-6  # 126 m from the core: half the multiple
    assert abs(radius(86.0) - (24.0 + 1.5 * spread)) < 1e-6  # 40 m: half way
    assert abs(radius(110.0) - (24.0 + 2.0 * spread)) < 1e-6  # 16 m: all of it


def test_a_vehicle_whose_p_proves_it_safe_is_left_outside_the_zone():
    k = ZoneKeeper(ZoneParams(far_share=0.0), window_packets=100)
    pos = np.array([[150.0, 40.0], [150.0, -30.0]])  # 36 m and 34 m from the estimate
    wide = _est(150.0, 4.0, 20.0, 10.0)  # radius 20 + 4 + 20 = 44 m: both vehicles inside
    z = k.update(wide, pos, np.array([0.6, 0.05]))[0]  # the first measures danger, the second is safe
    assert np.hypot(150.0 - z.x, -30.0 - z.y) > z.radius_m  # the safe one is outside
    assert z.radius_m >= 20.0 + 2.0  # never below r_tau + floor
    unsafe = ZoneKeeper(ZoneParams(far_share=0.0), window_packets=100).update(wide, pos, np.array([0.6, 0.45]))[0]
    assert unsafe.radius_m > 40.0  # a vehicle near P_tau proves nothing: no clipping


def test_where_p_is_link_loss_a_low_loss_clips_the_zone_less():
    """A link's loss is a cliff: a vehicle losing 5 % may be metres from 50 %, so a clip keeps half of
    the uncertainty term there, and all of the clip is kept where P is the jammer's own (JAM_P)."""
    pos = np.array([[150.0, -26.0]])  # 30 m from the estimate, measuring 5 %
    def zone(sensing: str) -> float:
        e = _est(150.0, 4.0, 20.0, 10.0)  # radius 20 + 4 + 20 = 44 m
        e.sensing = sensing
        return ZoneKeeper(ZoneParams(far_share=0.0), window_packets=100).update(e, pos, np.array([0.05]))[0].radius_m
    jam_p, link = zone("jam-p"), zone("radio")
    assert jam_p < 30.0  # the vehicle left outside
    assert link > jam_p and link >= 20.0 + 2.0 + 0.5 * 2.0 * np.hypot(10.0, 0.5) - 1e-6


def test_a_zone_clipped_by_a_swarm_proven_safe_leaves_it_the_planners_pad():
    """A zone known only to stop short of the swarm (reaching far past it) leaves every safe vehicle the
    pad the planner keeps beyond a zone's edge, so a re-plan does not push the nearest one further out
    each tick (the swarm spiralled away from a jammer it could not size); a zone reaching only a little
    past the vehicle is clipped as before, and so is every zone where P is link loss."""
    pos = np.array([[150.0, 94.0], [160.0, 110.0]])  # 90 m and more from the estimate, measuring 10 %
    def zone(sensing: str, pad: float) -> float:
        e = _est(150.0, 4.0, 70.0, 30.0)  # radius 70 + 4 + 40 = 114 m: the swarm inside
        e.sensing = sensing
        keeper = ZoneKeeper(ZoneParams(far_share=0.0, clip_pad_m=pad), window_packets=100)
        return keeper.update(e, pos, np.array([0.1, 0.1]))[0].radius_m
    assert abs(zone("jam-p", 0.0) - (90.0 - 1.0)) < 1e-6  # 1 m short of the nearest vehicle
    assert abs(zone("jam-p", 6.0) - (90.0 - 1.0 - 6.0)) < 1e-6  # ... and the pad (the zone reached 25 m past)
    assert abs(zone("radio", 6.0) - zone("radio", 0.0)) < 1e-6  # link loss: no pad taken off
    near = _est(150.0, 4.0, 78.0, 3.0)  # 78 + 4 + 2 x 3.04 = 88.1 m: short of the nearest vehicle
    near.sensing = "jam-p"
    z = ZoneKeeper(ZoneParams(far_share=0.0, clip_pad_m=6.0), window_packets=100).update(near, pos, np.array([0.1, 0.1]))
    assert abs(z[0].radius_m - (78.0 + 4.0 + 2.0 * np.hypot(3.0, 0.5))) < 1e-6  # not clipped: the pad takes nothing off
    bit = _est(150.0, 4.0, 84.0, 3.0)  # 94 m: 5 m past 89, under twice the pad
    bit.sensing = "jam-p"
    z = ZoneKeeper(ZoneParams(far_share=0.0, clip_pad_m=6.0), window_packets=100).update(bit, pos, np.array([0.1, 0.1]))
    assert abs(z[0].radius_m - 89.0) < 1e-6  # the plain clip, no pad taken off
    floor = _est(150.0, 4.0, 86.0, 30.0)
    floor.sensing = "jam-p"
    low = ZoneKeeper(ZoneParams(far_share=0.0, clip_pad_m=6.0), window_packets=100).update(floor, pos, np.array([0.1, 0.1]))
    assert abs(low[0].radius_m - (86.0 + 2.0)) < 1e-6  # never below r_tau + floor_m while that leaves the vehicles out


def test_a_safe_vehicle_is_never_inside_a_zone_whose_r_tau_reaches_past_it_where_p_is_the_jammers_own():
    """An estimate whose danger radius reaches past a vehicle that measures itself far from P_tau is
    wrong about the radius (scenario 1004 of sweep seed 1: r_tau 74-181 m for a 40 m jammer, a
    vehicle 60-85 m off measuring 25 %): with JAM_P the zone stops 1 m short of that vehicle instead
    of taking it in and sending it out radially; where P is link loss the estimate's disc is kept."""
    pos = np.array([[150.0, 64.0], [170.0, 70.0]])  # 60 m and more from the estimate, measuring 25 %
    def zone(sensing: str) -> tuple[float, float]:
        e = _est(150.0, 4.0, 90.0, 40.0)  # r_tau 90 m: both vehicles inside the estimated disc
        e.sensing = sensing
        z = ZoneKeeper(ZoneParams(far_share=0.0, clip_pad_m=6.0), window_packets=100).update(e, pos, np.array([0.25, 0.2]))[0]
        return z.radius_m, z.spread_m
    radius, spread = zone("jam-p")
    assert abs(radius - (60.0 - 1.0)) < 1e-6 and spread == 0.0  # just outside the nearest safe vehicle
    assert all(np.hypot(*(p - [150.0, 4.0])) > radius for p in pos)
    assert zone("radio")[0] >= 90.0 + 2.0 - 1e-6  # link loss: the estimate's own disc and its floor


def test_where_a_radio_measured_the_cliff_is_inside_the_nearest_zone():
    k = ZoneKeeper(ZoneParams(far_share=0.0, margin_m=4.0))
    e = _est(150.0, 4.0, 20.0, 2.0)
    plain = k.update(e, FAR, SAFE_P)[0].radius_m
    e.cliff_xy = np.array([[150.0, 4.0 + plain + 10.0], [400.0, 4.0]])  # 10 m beyond the edge, and far off
    z = k.update(e, FAR, SAFE_P)[0]
    assert abs(z.radius_m - (plain + 10.0 + 4.0)) < 1e-6  # the near point inside, margin_m deep; the far one ignored
    again = k.update(None, FAR, SAFE_P)[0]  # an uninformative tick keeps the points
    assert abs(again.radius_m - z.radius_m) < 1e-6


def test_two_jammers_are_two_tracks_and_uninformative_ticks_keep_them():
    k = ZoneKeeper()
    two = Estimate(jammers=[_est(100.0, 0.0).jammers[0], _est(250.0, 50.0).jammers[0]], informative=True)
    assert len(k.update(two, FAR, SAFE_P)) == 2
    assert len(k.update(Estimate(jammers=[], informative=False), FAR, SAFE_P)) == 2


def test_beside_a_second_jammer_a_zone_grows_to_where_the_combined_loss_reaches_p_tau():
    """The stub jams at the combined ``1 - prod (1 - P_j)``: a vehicle on a jammer's own disc
    edge, on the side of a second jammer, is already jammed there; the zone's core is where
    the combined loss is P_tau."""
    p_tau, r1, r2, d = 0.5, 20.0, 25.0, 100.0
    jam = [Jammer(0.0, 0.0, strength_for_radius(r1, p_tau)), Jammer(d, 0.0, strength_for_radius(r2, p_tau))]
    assert disruption(np.array([r1, 0.0]), jam) > p_tau  # on the first disc's own edge, facing the other: jammed
    r = combined_r_tau(r1, [(d, r2)], p_tau)
    assert r > r1 + 1.0
    assert abs(disruption(np.array([r, 0.0]), jam) - p_tau) < 1e-3  # the grown edge: the combined P is P_tau
    assert combined_r_tau(r1, [], p_tau) == r1  # alone: its own disc
    assert combined_r_tau(r1, [(1000.0, r2)], p_tau) - r1 < 1e-3  # a jammer far away adds nothing to speak of
    assert combined_r_tau(r1, [(50.0, r2)], p_tau) == 1.25 * r1  # the gap between them jammed: a quarter more
    assert combined_r_tau(r1, [(124.0, 100.0)], p_tau) == 1.25 * r1  # a far estimate too strong swells it no more

    q = ZoneParams(margin_m=4.0, sigma_k=0.0, far_share=0.0, reaction_share=0.0)
    two = Estimate(jammers=[_est(0.0, 0.0, r1).jammers[0], _est(d, 0.0, r2).jammers[0]], informative=True)
    z1 = ZoneKeeper(q, p_tau).update(two, FAR, SAFE_P)[0]
    assert abs(z1.radius_m - (r + 4.0)) < 1e-6
    alone = ZoneKeeper(q, p_tau).update(_est(0.0, 0.0, r1), FAR, SAFE_P)[0]
    assert abs(alone.radius_m - (r1 + 4.0)) < 1e-6


def test_the_reaction_distance_is_room_for_a_zone_that_moves_not_for_one_that_stays_put():
    q = ZoneParams(margin_m=4.0, sigma_k=2.0, far_share=0.0)
    k = ZoneKeeper(q)
    core = 20.0 + 4.0 + 2.0 * np.hypot(2.0, 0.5)
    first = k.update(_est(150.0, 4.0), FAR, SAFE_P, extra_m=10.0)[0]
    assert abs(first.radius_m - core - 10.0) < 1e-6  # a jammer just found: all of it
    for _ in range(8):
        still = k.update(_est(150.0, 4.0), FAR, SAFE_P, extra_m=10.0)[0]
    assert abs(still.radius_m - core) < 1e-6  # it stayed put: a path round it stays safe
    for _ in range(3):  # the estimates move 3 m east: the median centre follows once they are the majority
        moved = k.update(_est(153.0, 4.0), FAR, SAFE_P, extra_m=10.0)[0]
    assert abs(moved.x - 153.0) < 1e-6 and abs(moved.radius_m - core - 3.0) < 1e-6  # room for as far as it moved
    for _ in range(8):
        k.update(_est(153.0, 4.0), FAR, SAFE_P, extra_m=10.0)
    for _ in range(3):  # then its r_tau grows by 2 m: room for the 2 m
        grown = k.update(_est(153.0, 4.0, 22.0), FAR, SAFE_P, extra_m=10.0)[0]
    assert abs(grown.radius_m - (core + 2.0) - 2.0) < 1e-6
    whole = ZoneKeeper(ZoneParams(margin_m=4.0, sigma_k=2.0, far_share=0.0, reaction_by_growth=False))
    for _ in range(8):
        z = whole.update(_est(150.0, 4.0), FAR, SAFE_P, extra_m=10.0)[0]
    assert abs(z.radius_m - core - 10.0) < 1e-6
