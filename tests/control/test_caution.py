"""React before the cliff (``gcs.control.caution``): when a rise of loss is one, what slows
the swarm, and that every caution ends with its reason."""
from __future__ import annotations

import numpy as np

from gcs.control.caution import Caution, CautionParams, rising
from gcs.control.decision import LossTrend, VehicleView
from models.estimator.snapshot import Estimate, JammerEstimate


def _view(sysid: int, recent: tuple[int, int], before: tuple[int, int] = (0, 40), base: tuple[int, int] = (2, 200),
          x: float = 0.0) -> VehicleView:
    return VehicleView(sysid, x, 0.0, True, loss=LossTrend(recent, before, base))


def _jammer(x: float, std: float) -> Estimate:
    return Estimate([JammerEstimate(x, 0.0, 0.9, 20.0, np.eye(2) * std ** 2, std)])


def test_a_rise_is_several_windows_above_the_one_before_and_the_far_field() -> None:
    q = CautionParams()
    assert rising(LossTrend((6, 20), (0, 40), (2, 200)), q)  # 30 % now, none before
    assert not rising(LossTrend((1, 20), (0, 40), (0, 200)), q)  # one lost frame is no rise
    assert not rising(LossTrend((3, 100), (6, 200), (12, 400)), q)  # a steady 3 % far field is no rise
    assert not rising(LossTrend((3, 20), (5, 40), (2, 200)), q)  # 15 % now but 12 % before: not rising
    assert not rising(LossTrend((6, 20), (0, 40), (60, 200)), q)  # as high as its own far field (30 %)


def test_an_unexplained_rise_slows_the_swarm_to_the_caution_speed_at_once() -> None:
    c = Caution()
    up = [_view(1, (6, 20)), _view(2, (0, 20))]
    order = c.update(0.0, up, None, 5.0, 1.5)  # one tick: the curve leaves no time to wait for a second
    assert order is not None and order.speed_mps == round(c.caution_speed(5.0, 1.5), 1)
    # loss may grow by 25 % in one cycle at most on a curve of width 3.3 m: 3.3 m per 1.5 s
    assert order.speed_mps == 2.2
    assert "loss rising on vehicle(s) [1]" in order.reason and "no informative estimate" in order.reason
    assert c.update(1.0, up, None, 5.0, 1.5) is None  # once, not every tick


def test_a_rise_beside_a_confident_zone_still_slows_until_the_loss_levels_off() -> None:
    c = Caution()
    up = [_view(1, (6, 20))]
    sure = _jammer(30.0, 5.0)  # 30 m from the vehicle, r_tau 20 m, zone std 7 m: confident
    order = c.update(0.5, up, sure, 5.0, 1.5)  # but the loss still rises: the zone may be wrong
    assert order is not None and "still rising beside the zones estimated" in order.reason
    level = [_view(1, (6, 20), before=(12, 40))]  # 30 % now and before: levelled off beside the zone
    end = c.update(1.0, level, sure, 5.0, 1.5)
    assert end is not None and end.speed_mps is None and "estimate confident, a zone at (30, 0) r 20 m" in end.reason
    assert c.update(1.5, level, sure, 5.0, 1.5) is None and not c.active  # explained: no new caution
    unsure = _jammer(30.0, 30.0)  # stated zone std 42 m: too uncertain to plan around
    c2 = Caution()
    c2.update(0.0, level, unsure, 5.0, 1.5)
    assert not c2.active  # a level loss is no rise: nothing begins


def test_loss_that_falls_back_ends_a_caution() -> None:
    c = Caution()
    assert c.update(0.5, [_view(1, (6, 20))], None, 5.0, 1.5) is not None
    assert c.update(1.0, [_view(1, (4, 20))], None, 5.0, 1.5) is None  # 20 %: still worrying
    end = c.update(3.0, [_view(1, (0, 20))], None, 5.0, 1.5)
    assert end is not None and "loss below 5% on every vehicle" in end.reason


def test_a_phantom_cannot_stop_the_swarm_for_good() -> None:
    c, q = Caution(), CautionParams()
    high = [_view(1, (6, 20))]
    c.update(0.5, high, None, 5.0, 1.5)
    end = c.update(q.max_s + 0.5, high, None, 5.0, 1.5)  # steady and unexplained: times out
    assert end is not None and end.speed_mps is None and "timed out after 30 s" in end.reason and not c.active
    assert c.update(q.max_s + 1.0, high, None, 5.0, 1.5) is None  # cooldown: no new caution at once
    for k in range(2):
        c.update(q.max_s + 0.5 + q.cooldown_s + 0.5 * k, high, None, 5.0, 1.5)
    assert c.active and c.count == 2


def _radio(std: float, margin_db: float, x: float = 60.0, fail_std: float | None = None) -> Estimate:
    """A radio estimate placed to ``std``; ``fail_std``: its radius's std from the failure point's uncertainty too."""
    e = Estimate([JammerEstimate(x, 0.0, 0.9, 30.0, np.eye(2) * std ** 2, fail_std or 1.0, 1.0)], informative=True)
    e.sinr_margin_db, e.sensing = margin_db, "radio"
    return e


def test_a_radio_caution_ends_on_a_placed_jammer_and_that_jammer_answers_while_its_std_jitters() -> None:
    c, q = Caution(), CautionParams()
    need, hold = q.radio_confident_m, q.radio_confident_hold_m
    quiet = [_view(1, (0, 20))]
    order = c.update(0.0, quiet, _radio(need + 10.0, 12.0), 5.0, 1.5)  # the radio near its failure point, none placed
    assert order is not None and c.active and c.by_radio and f"placed to {need:g} m" in order.reason
    assert c.update(1.0, quiet, _radio(need + 3.0, 12.0), 5.0, 1.5) is None  # not placed well enough to end it
    end = c.update(2.0, quiet, _radio(need - 1.0, 12.0), 5.0, 1.5)
    assert end is not None and end.speed_mps is None and "estimate confident" in end.reason and not c.active
    # the same jammer's stated std back over the threshold: still answers the radio evidence, no new caution
    assert c.update(3.0, quiet, _radio(need + 3.0, 12.0), 5.0, 1.5) is None and not c.active
    # loosened past the hold: the radio evidence is unanswered again
    again = c.update(4.0, quiet, _radio(hold + 2.0, 12.0), 5.0, 1.5)
    assert again is not None and c.active
    # ... and a jammer elsewhere is not the one that answered
    c2 = Caution()
    c2.update(0.0, quiet, _radio(need + 10.0, 12.0), 5.0, 1.5)
    c2.update(1.0, quiet, _radio(need - 1.0, 12.0), 5.0, 1.5)
    assert not c2.active
    assert c2.update(2.0, quiet, _radio(need + 3.0, 12.0, x=200.0), 5.0, 1.5) is not None and c2.active


def test_a_loss_caution_that_times_out_hands_over_to_the_radio_evidence() -> None:
    """Loss rising unexplained for ``max_s`` may be a phantom, a radio near its failure point is not: the
    caution goes on as a radio caution (each vehicle its own radio's speed), not back to the cruise."""
    c, q = Caution(), CautionParams()
    high = [_view(1, (6, 20))]
    unplaced = q.radio_confident_m + 10.0
    c.update(0.5, high, None, 5.0, 1.5)
    assert c.active and not c.by_radio
    order = c.update(q.max_s + 0.5, high, _radio(unplaced, 4.0), 5.0, 1.5)
    assert order is not None and order.speed_mps is not None and "past the loss caution's" in order.reason
    assert c.active and c.by_radio and order.per_vehicle == {1: c.radio_speed(4.0, 5.0, 1.5, zoned=False)}


def test_a_radio_caution_outlasts_its_limit_only_while_a_radio_is_at_its_cliff() -> None:
    """A radio caution with no jammer placed times out after ``radio_max_s`` (no phantom holds the swarm
    for good), but not while a vehicle's own radio is within ``cliff_guard_db`` of failing: that link is no
    phantom, and the time-out sent vehicles at the cliff on at the cruise. It says so once, and ends once
    every radio is further from failing; no cooldown keeps a radio at its cliff from beginning another."""
    c, q = Caution(), CautionParams()
    quiet = [_view(1, (0, 20))]
    unplaced = q.radio_confident_m + 10.0
    assert c.update(0.0, quiet, _radio(unplaced, 8.0), 5.0, 2.0) is not None and c.by_radio
    c.update(1.0, quiet, _radio(unplaced, q.cliff_guard_db - 1.0), 5.0, 2.0)
    held = c.update(q.radio_max_s + 1.0, quiet, _radio(unplaced, q.cliff_guard_db - 1.0), 5.0, 2.0)
    assert held is not None and held.speed_mps is not None and "held past its" in held.reason and c.active
    assert c.update(q.radio_max_s + 2.0, quiet, _radio(unplaced, q.cliff_guard_db - 1.0), 5.0, 2.0) is None and c.active
    end = c.update(q.radio_max_s + 3.0, quiet, _radio(unplaced, q.cliff_guard_db + 2.0), 5.0, 2.0)
    assert end is not None and end.speed_mps is None and "timed out" in end.reason and not c.active
    assert c.update(q.radio_max_s + 4.0, quiet, _radio(unplaced, q.cliff_guard_db + 2.0), 5.0, 2.0) is None  # cooldown
    again = c.update(q.radio_max_s + 5.0, quiet, _radio(unplaced, q.cliff_guard_db - 1.0), 5.0, 2.0)
    assert again is not None and c.active
    c2 = Caution()  # further from failing: the limit holds
    c2.update(0.0, quiet, _radio(unplaced, 8.0), 5.0, 2.0)
    out = c2.update(q.radio_max_s + 1.0, quiet, _radio(unplaced, 8.0), 5.0, 2.0)
    assert out is not None and "timed out" in out.reason and not c2.active


def test_a_jammer_placed_far_from_a_radio_at_its_cliff_does_not_answer_it() -> None:
    """Two jammers: the first placed well, a vehicle's radio at its failure point 150 m from it, near the
    second. The first does not answer that radio (the caution holds); a placed jammer near it does, and
    any placed jammer answers a radio further from failing."""
    c, q = Caution(), CautionParams()
    quiet = [_view(1, (0, 20), x=210.0), _view(2, (0, 20), x=60.0)]

    def placed_at(x: float, std: float, margin_db: float) -> Estimate:
        e = _radio(std, margin_db, x=x)
        e.sinr_margins_xy = np.array([[210.0, 0.0, margin_db, 0.0], [60.0, 0.0, 12.0, 0.0]])
        return e
    at_cliff = q.cliff_guard_db - 1.0
    assert c.update(0.0, quiet, placed_at(60.0, q.radio_confident_m + 10.0, at_cliff), 5.0, 1.5) is not None
    order = c.update(1.0, quiet, placed_at(60.0, 5.0, at_cliff), 5.0, 1.5)  # placed to 5 m, r_tau 30 m, 150 m off
    assert c.active and (order is None or "ended" not in order.reason)
    end = c.update(2.0, quiet, placed_at(240.0, 5.0, at_cliff), 5.0, 1.5)
    assert end is not None and "accounts for the radio's SINR" in end.reason and not c.active
    c2 = Caution()
    assert c2.update(0.0, quiet, placed_at(60.0, q.radio_confident_m + 10.0, 6.0), 5.0, 1.5) is not None
    end2 = c2.update(1.0, quiet, placed_at(60.0, 5.0, 6.0), 5.0, 1.5)
    assert end2 is not None and "accounts for the radio's SINR" in end2.reason and not c2.active


def test_the_failure_points_uncertainty_does_not_hold_a_radio_caution() -> None:
    """The link's failure point is learned only from loss at the cliff: a jammer placed well whose zone is
    wide only from it ends the caution (the planner's zone keeps that uncertainty)."""
    c, q = Caution(), CautionParams()
    quiet = [_view(1, (0, 20))]
    c.update(0.0, quiet, _radio(q.radio_confident_m + 10.0, 12.0), 5.0, 1.5)
    wide = _radio(5.0, 12.0, fail_std=3.0 * q.radio_confident_m)
    assert wide.jammers[0].zone_std_m > 2.0 * q.radio_confident_m
    end = c.update(1.0, quiet, wide, 5.0, 1.5)
    assert end is not None and "estimate confident" in end.reason and not c.active


def test_a_radio_caution_speed_follows_the_margin_down_and_up() -> None:
    from gcs.control.planner import Zone

    c, q = Caution(), CautionParams()
    planned = [Zone(60.0, 0.0, 40.0, 10.0)]  # a zone planned round: the caution speed is the floor
    quiet = [_view(1, (0, 20))]
    begin = c.update(0.0, quiet, _radio(30.0, 14.0), 5.0, 2.0, zones=planned)  # 14 dB: the failure point 12 m further at least
    assert begin is not None and begin.speed_mps == q.radio_mps
    down = c.update(1.0, quiet, _radio(30.0, 3.0), 5.0, 2.0, zones=planned)  # 3 dB: 1.9 m, under one cycle's caution speed
    assert down is not None and down.speed_mps == round(c.caution_speed(5.0, 2.0), 1) and "slowed further" in down.reason
    assert c.update(2.0, quiet, _radio(30.0, 3.5), 5.0, 2.0, zones=planned) is None  # no chatter on a small change
    up = c.update(3.0, quiet, _radio(30.0, 9.0), 5.0, 2.0, zones=planned)  # past the closest point: 6.8 m of room, 3.4 m/s
    assert up is not None and up.speed_mps == round(c._room(9.0) / 2.0, 1) < q.radio_mps and "sped up" in up.reason
    assert c.active
    rising_loss = [_view(1, (6, 20))]
    assert c.update(4.0, rising_loss, _radio(30.0, 9.0), 5.0, 2.0, zones=planned).speed_mps == round(c.caution_speed(5.0, 2.0), 1)


def test_a_radio_estimate_that_bounds_the_failure_contour_gives_the_caution_room() -> None:
    """The failure point lies at least as far from its jammer as the radio estimate's nearest contour in
    any draw (``fail_near_m``): at the same margin a caution flies faster with it, never faster than the
    worst-case law allows without one, and an uninformative estimate gives the worst case."""
    c, q = Caution(), CautionParams()
    bare = _radio(q.radio_confident_m + 10.0, 5.0)
    near = _radio(q.radio_confident_m + 10.0, 5.0)
    near.jammers[0].fail_near_m = 3.0 * q.closest_fail_m
    assert c.closest_fail(bare) is None and c.closest_fail(near) == 3.0 * q.closest_fail_m
    slow, fast = (c.radio_speed(5.0, 5.0, 2.0, c.closest_fail(e)) for e in (bare, near))
    assert fast > slow >= round(c.caution_speed(5.0, 2.0), 1)
    assert abs(c._room(5.0, c.closest_fail(near)) - 3.0 * c._room(5.0)) < 1e-9
    near.informative = False
    assert c.closest_fail(near) is None


def test_with_no_zone_to_plan_round_a_radio_caution_flies_the_room_it_has_down_to_a_crawl() -> None:
    """The caution speed's floor is more room than a radio near its failure point has: with no zone the
    planner could steer round, the speed is the room per cycle, down to ``crawl_mps``; once a zone is
    planned round, the floor is the caution speed again, but not within ``cliff_crawl_db`` of failing."""
    from gcs.control.planner import Zone

    c, q = Caution(), CautionParams()
    quiet = [_view(1, (0, 20))]
    c.update(0.0, quiet, _radio(30.0, 8.0), 5.0, 2.0)
    near = c.update(1.0, quiet, _radio(30.0, 2.0), 5.0, 2.0)  # 2 dB: 1.2 m of room, 0.6 m/s
    assert near is not None and near.speed_mps == round(c._room(2.0) / 2.0, 1) < round(c.caution_speed(5.0, 2.0), 1)
    assert "no zone to plan round" in near.reason
    at = c.update(2.0, quiet, _radio(30.0, -0.5), 5.0, 2.0)  # past its failure point: no room
    assert at is not None and at.speed_mps == q.crawl_mps
    planned = [Zone(60.0, 0.0, 50.0, 10.0)]
    assert c.update(3.0, quiet, _radio(30.0, -0.5), 5.0, 2.0, zones=planned) is None  # at its cliff, zone or not
    near_cliff = q.cliff_crawl_db - 0.5  # its room per cycle, not the caution speed, zone or not
    assert c.radio_speed(near_cliff, 5.0, 2.0, zoned=True) == round(c._room(near_cliff) / 2.0, 1) < round(c.caution_speed(5.0, 2.0), 1)
    zoned = c.update(4.0, quiet, _radio(30.0, 4.0), 5.0, 2.0, zones=planned)  # 4 dB: 2.6 m of room, 1.3 m/s
    assert zoned is not None and zoned.speed_mps == round(c.caution_speed(5.0, 2.0), 1) > round(c._room(4.0) / 2.0, 1)


def test_each_vehicle_gets_the_radio_caution_speed_its_own_margin_allows() -> None:
    """A vehicle's radio margin bounds its own distance to the failure point: the one at the cliff is slow,
    one 10 dB further from failing may fly faster (never past ``radio_mps``), one with no reading of its
    own gets the swarm's least margin, and one whose reading is old the least of the two, over the cycle
    and the reading's age."""
    from gcs.control.planner import Zone

    c, q = Caution(), CautionParams()
    planned = [Zone(60.0, 0.0, 40.0, 10.0)]
    views = [_view(s, (0, 20), x=20.0 * (s - 1)) for s in (1, 2, 3, 4)]
    e = _radio(30.0, 4.0)  # the swarm's least margin: 4 dB
    e.sinr_margins_xy = np.array([[0.0, 0.0, 4.5, 0.0], [20.0, 0.0, 14.0, 0.0], [60.0, 0.0, 8.0, 5.0]])
    order = c.update(0.0, views, e, 8.0, 2.0, zones=planned)
    assert order is not None and order.per_vehicle is not None
    each = order.per_vehicle
    assert each[1] == c.radio_speed(4.5, 8.0, 2.0)
    assert each[2] == q.radio_mps > each[1]  # 14 dB: more room than radio_mps per cycle, capped
    assert each[3] == c.radio_speed(4.0, 8.0, 2.0)  # no reading of its own
    assert each[4] == c.radio_speed(4.0, 8.0, 7.0) < each[3]  # 5 s old: no higher than the swarm's, over 2 + 5 s
    assert order.speed_mps == min(each.values())
    assert "each by its own radio's margin" in order.reason
    rising_loss = [_view(1, (6, 20), x=0.0), *views[1:]]  # loss rising: none faster than the caution speed,
    slow = c.update(1.0, rising_loss, e, 8.0, 2.0, zones=planned)  # and the ones held slower stay so
    floor = round(c.caution_speed(8.0, 2.0), 1)
    assert slow is not None and slow.per_vehicle == {k: min(v, floor) for k, v in each.items()}
    assert slow.per_vehicle[4] == each[4] < floor and "slowed further" in slow.reason


def test_with_no_vehicle_to_give_its_own_a_radio_caution_is_the_swarms() -> None:
    c = Caution()
    order = c.update(0.0, [], _radio(30.0, 6.0), 5.0, 2.0)
    assert order is not None and order.per_vehicle is None and order.speed_mps == c.radio_speed(6.0, 5.0, 2.0, zoned=False)
