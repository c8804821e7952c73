"""The interference estimator (``models.estimator.interference``) on hand-made sinr fields: it
places the jammer from the noise the radios measure, its zone is near the true contour, its
uncertainty is honest, the failure SINR is learned from (ratio, loss) pairs, and the combined
estimator is exactly the loss tracker when no vehicle sends RADIO_STATUS."""
from __future__ import annotations

import math

import numpy as np

from gcs.control.caution import CautionParams
from gcs.fleet.radio import sik_dbm
from models.estimator.interference import CombinedEstimator, FailureSinr, InterferenceEstimator, rnr_db
from models.estimator.snapshot import Snapshot
from models.world.field import SinrField
from models.world.sinr import LinkBudget, SinrJammer, tx_for_r50
from sitl_stub.link import radio_levels, sik_units

LINK = LinkBudget()
JAMMER = (150.0, 4.0)
# the six-vehicle triangle, lead at its front (x), 10 m spacing
FORMATION = np.array([[0.0, 0.0], [-8.7, 5.0], [-8.7, -5.0], [-17.3, 10.0], [-17.3, 0.0], [-17.3, -10.0]])


def _field(sigma_db: float, seed: int = 3) -> SinrField:
    return SinrField([SinrJammer(*JAMMER, tx_for_r50(25.0, JAMMER, LINK), sigma_db, 30.0)], LINK, 0.5, seed=seed)


def _fly(est, field: SinrField, leads: np.ndarray, lateral: float = 0.0, seed: int = 0, loss: bool = True,
         each=None):
    """Fly the formation's lead along ``leads`` (x), one reading per vehicle per second, as SiK reports them;
    ``each(est)`` after every update."""
    rng = np.random.default_rng(seed)
    out = None
    for k, x in enumerate(leads):
        pos = np.array([x, lateral * math.sin(k / 6.0)]) + FORMATION
        rssi, noise = np.zeros(6), np.zeros(6)
        for i, p in enumerate(pos):
            vr, vn, _, _ = radio_levels(field, LINK, (float(p[0]), float(p[1])))
            rssi[i] = sik_dbm(sik_units(vr + rng.normal(0.0, 1.0)))
            noise[i] = sik_dbm(sik_units(vn + rng.normal(0.0, 1.0)))
        p_true = field.loss(pos) if loss else np.zeros(6)
        snap = Snapshot(pos, np.zeros_like(pos), p_true, np.zeros(6), t=float(k), window_packets=35,
                        rssi_dbm=rssi, noise_dbm=noise, radio_t=np.full(6, float(k)))
        out = est.update(snap)
        if each is not None:
            each(est)
    return out


def test_from_150_to_60_m_it_fits_the_jammer_but_does_not_claim_it() -> None:
    """One track's readings 60-150 m away fix the range, not the bearing, once 2-3 dB of correlated
    shadowing is allowed for: the best fit is near the jammer, the estimate says it is not sure
    (its stated std over twice its error, and far from what ends a radio caution)."""
    est = InterferenceEstimator()
    e = _fly(est, _field(0.0), np.arange(0.0, 91.0, 1.5), lateral=15.0, loss=False)  # lead 150 -> 60 m away
    j = est.last_fit
    err = math.dist((j.x, j.y), JAMMER) if j is not None else math.inf
    assert j is not None and err < 10.0
    assert e is not None and j.pos_std_m > 2.0 * err and j.placed_std_m > CautionParams().radio_confident_hold_m


def test_from_150_to_35_m_it_finds_the_jammer_and_a_zone_near_the_true_contour() -> None:
    for sigma, seed in ((0.0, 3), (2.0, 3), (2.0, 1)):
        field = _field(sigma, seed)
        est = InterferenceEstimator()
        e = _fly(est, field, np.arange(0.0, 116.0, 1.0), lateral=15.0, seed=seed)  # lead 150 -> 35 m, losses seen
        assert e is not None and e.informative and len(e.jammers) == 1, (sigma, seed)
        j = e.jammers[0]
        err = math.dist((j.x, j.y), JAMMER)
        assert err < 20.0 and err <= 2.0 * j.pos_std_m + 5.0, (sigma, seed, j.x, j.y, j.pos_std_m)
        z = field.zones()[0]  # the true 50 % contour's nearest and farthest edge
        assert z["r50_min_m"] <= j.r_tau_m <= 2.0 * z["r50_m"], (sigma, seed, j.r_tau_m, z["r50_min_m"], z["r50_m"])
        assert abs(est.failure.mid - rnr_db(LINK.mid_db)) < 1.5  # learned: the radio's 6 dB SINR, 7 dB ratio


def test_with_shadowing_its_stated_uncertainty_covers_its_error() -> None:
    for seed in (1, 2, 3):
        est = InterferenceEstimator()
        _fly(est, _field(2.0, seed), np.arange(0.0, 91.0, 1.5), seed=seed, loss=False)
        j = est.last_fit
        assert j is not None
        err = math.dist((j.x, j.y), JAMMER)
        assert err <= 3.0 * j.pos_std_m + 10.0, (seed, j.x, j.y, j.pos_std_m)  # never a confident wrong place


def _two_jammer_flight(sigma_db: float, seed: int) -> tuple[InterferenceEstimator, list[tuple[float, float]]]:
    """The formation flown past a 15 m jammer (45 m to one side) toward a 25 m one 150 m on, up to 27 m
    from it (its lead inside the contour: the readings, not a plan, are under test)."""
    jams = [(150.0, 45.0, 15.0), (300.0, -20.0, 25.0)]
    field = SinrField([SinrJammer(x, y, tx_for_r50(r, (x, y), LINK), sigma_db, 30.0) for x, y, r in jams], LINK, 0.5,
                      seed=seed)
    est = InterferenceEstimator()
    _fly(est, field, np.arange(0.0, 275.0, 1.5), seed=seed)
    return est, [(x, y) for x, y, _ in jams]


def test_two_jammers_on_the_route_are_fitted_as_two() -> None:
    """One jammer fitted to two sat between them (the first's estimate dragged 30 m toward the second,
    the second never placed): the pair is fitted once the second is heard over the first."""
    for sigma, seed in ((0.0, 1), (2.0, 1)):
        est, truth = _two_jammer_flight(sigma, seed)
        fits = est.last_fits
        assert len(fits) == 2, (sigma, seed, [(f.x, f.y) for f in fits])
        for (x, y), f in zip(truth, sorted(fits, key=lambda f: f.x)):
            assert math.dist((x, y), (f.x, f.y)) < 20.0, (sigma, seed, (x, y), (f.x, f.y))


def test_one_shadowed_jammer_is_never_fitted_as_two() -> None:
    """3 dB of shadowing correlated over 60 m (twice what the fit assumes) is no second jammer."""
    field = SinrField([SinrJammer(*JAMMER, tx_for_r50(25.0, JAMMER, LINK), 3.0, 60.0)], LINK, 0.5, seed=1)
    fitted: list[int] = []
    _fly(InterferenceEstimator(), field, np.arange(0.0, 116.0, 1.0), lateral=15.0, seed=1,
         each=lambda est: fitted.append(len(est.last_fits)))
    assert len(fitted) == 116 and max(fitted) == 1 and fitted[-1] == 1


def test_no_estimate_without_interference_above_the_floor() -> None:
    quiet = SinrField([SinrJammer(*JAMMER, -60.0, 0.0, 30.0)], LINK, 0.5)  # a jammer lost in the noise
    e = _fly(InterferenceEstimator(), quiet, np.arange(0.0, 40.0, 2.0), loss=False)
    assert e is not None and not e.informative and e.jammers == []


def test_the_failure_point_is_learned_from_ratio_and_loss_pairs() -> None:
    f = FailureSinr(prior_mid_db=12.0, prior_std_db=3.0, prior_width_db=2.0)
    rng = np.random.default_rng(0)
    true_mid, true_w = 7.0, 1.2
    for s in rng.uniform(2.0, 20.0, 300):
        p = 1.0 / (1.0 + math.exp((s - true_mid) / true_w))
        f.add(float(s), float(rng.binomial(40, p)), 40.0)
    f.fit()
    assert abs(f.mid - true_mid) < 0.5 and abs(f.width - true_w) < 0.4, (f.mid, f.width)
    assert abs(f.at(0.5) - f.mid) < 1e-9 and f.at(0.1) > f.at(0.5)
    prior_only = FailureSinr(12.0, 3.0, 2.0)
    prior_only.fit()
    assert prior_only.mid == 12.0  # no pairs: the prior
    assert rnr_db(6.0) > 6.0 and abs(rnr_db(30.0) - 30.0) < 0.01


def test_a_failure_point_held_at_its_floor_is_drawn_at_its_floor() -> None:
    # a paper world's loss is a law of the distance to the jammer alone, not of the ratio (which the GCS's
    # distance sets too): pairs far from the cliff losing 8-12 % at every ratio. The logistic fits at its
    # widest with its midpoint far under the floor (as flights fitted it: 1004 of the paper sweep, seed 1),
    # and its wide variance must not put draws of the stated failure point above the floor
    est = InterferenceEstimator()
    rng = np.random.default_rng(1)
    for s in rng.uniform(6.0, 25.0, 300):
        est.failure.add(float(s), float(rng.binomial(100, 0.12 - 0.002 * (s - 6.0))), 100.0)
    est.failure.fit()
    floor = est.failure.prior[0] - est.q.max_learn_down_db
    assert est.failure.at(0.5) < floor - 3.0 * math.sqrt(est.failure.cov[0, 0])  # the floor holds it
    assert math.sqrt(est.failure.cov[0, 0]) > 1.0  # ... and the fit's own variance is wide
    assert est.fail_point() == floor
    draws = est.fail_draws(np.random.default_rng(0), 64)
    assert np.all(draws >= floor) and float(np.max(draws)) - floor < 0.1
    # a point learned above the floor is drawn about itself, both ways
    sure = InterferenceEstimator()
    for s in rng.uniform(2.0, 25.0, 300):
        p = 1.0 / (1.0 + math.exp((s - 14.0) / 1.5))
        sure.failure.add(float(s), float(rng.binomial(40, p)), 40.0)
    sure.failure.fit()
    d = sure.fail_draws(np.random.default_rng(0), 256)
    assert sure.fail_point() > floor + 1.0
    assert np.min(d) < sure.fail_point() < np.max(d) and abs(float(np.mean(d)) - sure.fail_point()) < 0.2


class _Tracker:
    """A stand-in loss tracker: answers fixed estimates, counts calls (the combiner's contract only)."""

    def __init__(self) -> None:
        from models.estimator.snapshot import Estimate, JammerEstimate

        self.calls = 0
        self.answer = Estimate([JammerEstimate(140.0, 0.0, 0.97, 12.0, np.eye(2) * 25.0, 4.0)])

    def update(self, snap):
        self.calls += 1
        return self.answer

    def reset(self) -> None:
        self.calls = 0


def test_the_combined_estimator_is_the_tracker_when_no_vehicle_sends_radio_status() -> None:
    from models.estimator.tracker import Tracker

    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    snaps = [Snapshot(pos + [3.0 * k, 0.0], np.zeros((3, 2)), np.array([0.01, 0.05 * k, 0.0]), np.zeros(3),
                      t=float(k), window_packets=40) for k in range(6)]
    plain, combined = Tracker(), CombinedEstimator(Tracker(), InterferenceEstimator())
    for s in snaps:
        a, b = plain.update(s), combined.update(s)
        assert a.informative == b.informative and len(a.jammers) == len(b.jammers)
        for ja, jb in zip(a.jammers, b.jammers):
            assert (ja.x, ja.y, ja.r_tau_m, ja.A) == (jb.x, jb.y, jb.r_tau_m, jb.A)
            assert np.array_equal(ja.cov_xy, jb.cov_xy)
    assert b.sensing == "loss-only" and math.isinf(b.sinr_margin_db)  # 5 s with no JAM_P nor RADIO_STATUS


def test_where_both_place_a_jammer_the_larger_zone_is_kept() -> None:
    field = _field(0.0)
    t = _Tracker()
    combined = CombinedEstimator(t, InterferenceEstimator())
    e = _fly(combined, field, np.arange(0.0, 116.0, 1.0), lateral=15.0)
    assert t.calls > 0 and e.sensing == "radio"
    assert e.informative and len(e.jammers) == 1  # matched: one jammer, not two
    assert e.jammers[0].r_tau_m > 12.0  # the interference zone, larger than the tracker's 12 m


def test_a_loss_fit_that_does_not_place_the_jammer_never_takes_the_radio_ones_place() -> None:
    """Without JAM_P a paper-model fit of link loss can claim a km-wide zone placed to +- 200 m: the
    radio's jammer, placed, is kept (the zone the planner keeps out of, and what ends a radio caution)."""
    from models.estimator.snapshot import Estimate, JammerEstimate

    t = _Tracker()
    t.answer = Estimate([JammerEstimate(140.0, 0.0, 0.999, 300.0, np.eye(2) * 200.0 ** 2, 100.0)])
    e = _fly(CombinedEstimator(t, InterferenceEstimator()), _field(0.0), np.arange(0.0, 116.0, 1.0), lateral=15.0)
    assert e.informative and len(e.jammers) == 1
    j = e.jammers[0]
    assert j.r_tau_m < 100.0 and j.pos_std_m < 40.0 and math.dist((j.x, j.y), JAMMER) < 20.0


def test_where_a_radio_measured_itself_near_failing_is_a_cliff_point() -> None:
    """Cliff points are where a vehicle's ratio came within ``cliff_db`` of the failure point: near the
    true contour on the way in, none far out."""
    field = _field(0.0)
    combined = CombinedEstimator(_Tracker(), InterferenceEstimator())
    far = _fly(combined, field, np.arange(0.0, 60.0, 1.0), lateral=15.0, loss=False)  # lead 150 -> 90 m away
    assert far.cliff_xy is not None and len(far.cliff_xy) == 0
    combined.reset()
    near = _fly(combined, field, np.arange(0.0, 128.0, 1.0), lateral=15.0)  # lead 150 -> 22 m, losses seen
    assert near.cliff_xy is not None and len(near.cliff_xy) > 0
    d = np.linalg.norm(near.cliff_xy - np.array(JAMMER), axis=1)
    r50 = field.zones()[0]["r50_m"]
    assert d.max() < 2.5 * r50 and d.min() > 0.8 * field.zones()[0]["r50_min_m"]


def test_one_reading_low_by_its_noise_is_no_cliff_point_two_in_a_row_are() -> None:
    """One vehicle's radio reads 20 dB a second, once 15 dB low (a reading's noise, far out), later twice in
    a row (it flew near the cliff): only the pair are cliff points (one reading alone put points 100-150 m
    from a 27-49 m contour, and a zone grown round them)."""
    est = InterferenceEstimator()
    low = {5: 5.0, 10: 5.0, 11: 5.0}  # the ratio (dB) where it is not 20
    for k in range(15):
        ratio = low.get(k, 20.0)
        est.update(Snapshot(np.array([[10.0 * k, 0.0]]), np.zeros((1, 2)), np.zeros(1), np.zeros(1), t=float(k),
                            rssi_dbm=np.array([-100.0 + ratio]), noise_dbm=np.array([-100.0]), radio_t=np.array([float(k)])))
    assert est.fail_point() + est.q.cliff_db < 20.0
    pts = est.cliff_points(14.0)
    assert sorted(pts[:, 0].tolist()) == [100.0, 110.0]
