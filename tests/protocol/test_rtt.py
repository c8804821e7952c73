"""The RFC 6298 estimator: SRTT, RTTVAR, RTO bounds, back-off past the loss's grace."""
from __future__ import annotations

import math

import pytest

from gcs.protocol.rtt import GRANULARITY_S, INITIAL_RTO_S, MAX_RTO_S, MIN_RTO_S, RttEstimator


def test_before_any_sample_the_initial_rto_holds() -> None:
    est = RttEstimator()
    assert est.srtt_s is None and est.rto_s == INITIAL_RTO_S and est.duplicate_window_s == 0.0


def test_first_sample_sets_srtt_and_half_of_it_as_rttvar() -> None:
    est = RttEstimator(min_rto_s=0.0)
    est.sample(0.1)
    assert est.srtt_s == pytest.approx(0.1) and est.rttvar_s == pytest.approx(0.05)
    assert est.rto_s == pytest.approx(0.1 + 4 * 0.05)  # SRTT + K RTTVAR
    assert est.duplicate_window_s == pytest.approx(0.15)


def test_later_samples_follow_rfc_6298_gains() -> None:
    est = RttEstimator(min_rto_s=0.0)
    est.sample(0.1)
    est.sample(0.3)
    rttvar = 0.75 * 0.05 + 0.25 * abs(0.1 - 0.3)  # RTTVAR before SRTT, beta = 1/4
    srtt = 0.875 * 0.1 + 0.125 * 0.3  # alpha = 1/8
    assert est.rttvar_s == pytest.approx(rttvar) and est.srtt_s == pytest.approx(srtt)
    assert est.rto_s == pytest.approx(srtt + 4 * rttvar) and est.samples == 2


def test_granularity_floor_and_ceiling() -> None:
    steady = RttEstimator(min_rto_s=0.0)
    for _ in range(200):
        steady.sample(0.05)
    assert steady.rto_s == pytest.approx(0.05 + GRANULARITY_S, rel=1e-3)  # RTTVAR ~ 0: G is left
    fast = RttEstimator.seeded(0.0005)
    assert fast.rto_s == MIN_RTO_S
    slow = RttEstimator.seeded(10.0)
    assert slow.rto_s == MAX_RTO_S


def test_bad_samples_change_nothing() -> None:
    est = RttEstimator.seeded(0.1)
    before = (est.srtt_s, est.rttvar_s, est.samples)
    for bad in (float("nan"), float("inf"), -0.01):
        est.sample(bad)
    assert (est.srtt_s, est.rttvar_s, est.samples) == before
    assert RttEstimator.seeded(math.nan).srtt_s is None


def test_back_off_doubles_per_timeout_in_a_row_capped_and_progress_resets() -> None:
    est = RttEstimator.seeded(0.04, min_rto_s=0.0)
    base = est.rto_s
    seen = []
    for _ in range(6):
        est.timed_out()
        seen.append(est.rto_s)
    assert seen == pytest.approx([base * 2, base * 4, base * 8, base * 8, base * 8, base * 8])  # max_backoff 3
    est.progressed()
    assert est.rto_s == pytest.approx(base) and est.timeouts == 6
    est.timed_out()
    est.sample(0.04)  # a new sample is progress too
    assert est.backoff == 0


def test_back_off_never_passes_the_ceiling() -> None:
    est = RttEstimator.seeded(1.0)
    for _ in range(5):
        est.timed_out()
    assert est.rto_s == MAX_RTO_S


def test_grace_from_loss_waits_out_what_loss_explains() -> None:
    est = RttEstimator.seeded(0.01, min_rto_s=0.0)
    est.expect_loss(0.0)
    assert est.grace == 0
    est.expect_loss(0.5)  # a round trip fails with 0.75: 0.75^11 < 0.05 <= 0.75^10
    assert est.grace == 11
    base = est.rto_s
    for _ in range(11):
        est.timed_out()
    assert est.rto_s == pytest.approx(base)
    est.timed_out()
    assert est.rto_s == pytest.approx(2 * base)
    grades = []
    for loss in (0.1, 0.3, 0.5, 0.7, 1.0, float("nan")):
        est.expect_loss(loss)
        grades.append(est.grace)
    assert grades[:5] == sorted(grades[:5]) and grades[4] == 50 and grades[5] == 0
