"""The model-free danger zone (``models.estimator.zone``): on a radio-physics world (loss
logistic in SINR: a cliff) it finds the true 50 % contour where the paper's exponential puts
it far too close; a fit that cannot tell never shrinks the zone below what the measurements
allow; far-field loss on every vehicle is not a zone."""
from __future__ import annotations

import math

import numpy as np

from models.estimator import zone as zm
from models.estimator.likelihood import fit, r_tau_from_s, s_from_r_tau
from models.estimator.snapshot import JammerEstimate
from models.world.field import SinrField
from models.world.sinr import LinkBudget, SinrJammer, tx_for_r50

JAMMER = (150.0, 30.0)
PACKETS = 50


def _cliff_world(r50: float = 25.0) -> SinrField:
    link = LinkBudget()
    return SinrField([SinrJammer(*JAMMER, tx_for_r50(r50, JAMMER, link), shadow_sigma_db=0.0)], link, 0.5, seed=1)


def _measurements(field: SinrField, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vehicles on one side of the jammer (bearings -60..60 degrees), 12-70 m from it, as a
    swarm sees it while it closes in and turns away: packet-loss shares of 50-packet windows."""
    ang = np.radians(rng.uniform(-60.0, 60.0, 240)) - math.pi / 2
    d = rng.uniform(12.0, 70.0, 240)
    pos = np.stack([JAMMER[0] + d * np.cos(ang), JAMMER[1] + d * np.sin(ang)], axis=1)
    pm = rng.binomial(PACKETS, field.loss(pos)) / PACKETS
    return pos, pm, np.full(len(pm), float(PACKETS))


def test_the_zone_finds_the_cliff_where_the_paper_model_puts_it_too_close() -> None:
    field = _cliff_world(25.0)
    truth = field.zones()[0]
    r50_lo, r50_hi = truth["r50_min_m"], truth["r50_m"]  # the contour is not a circle (the GCS link)
    rng = np.random.default_rng(3)
    pos, pm, w = _measurements(field, rng)
    start = np.array([JAMMER[0] + 8.0, JAMMER[1] - 8.0])
    z = zm.fit_zone(pos, pm, w, "binomial", 0.5, start, 12.0)
    assert z is not None
    assert r50_lo - 3.0 <= z.r_tau_m <= r50_hi + 3.0
    assert math.hypot(z.x - JAMMER[0], z.y - JAMMER[1]) < 5.0
    assert z.kappa > 3.0  # a cliff, not the paper's exponential
    # the paper's model on the same measurements, fitted from the truth: far too small a zone
    th0 = np.array([[[*JAMMER, float(s_from_r_tau(25.0, 0.5, 1.0))]]])
    th, _, _ = fit(th0, pos[None], pm[None], w[None], "binomial", 1.0, iters=40)
    r_paper = float(r_tau_from_s(th[0, 0, 2], 0.5, 1.0))
    assert r_paper < 0.8 * r50_lo < z.r_tau_m


def _paper(r: float, std: float = 1.0) -> JammerEstimate:
    return JammerEstimate(x=JAMMER[0], y=JAMMER[1], A=0.5 ** (1.0 / r), r_tau_m=r, cov_xy=np.eye(2), r_tau_std_m=std)


def _zone(r: float, std: float, phi: float) -> zm.ZoneFit:
    return zm.ZoneFit(JAMMER[0], JAMMER[1], r, 6.0, 0.0, r, std, np.eye(4), phi, 0.0)


def test_a_bad_or_uncertain_fit_does_not_shrink_the_zone() -> None:
    # the zone fits far better than the paper model (its nll 50 lower) but badly (phi 5):
    # its upper bound, not its point, replaces the paper model's small radius
    bad = _zone(22.0, 4.0, 5.0)
    out = zm.merge(_paper(6.0), paper_nll=50.0, zone=bad, p_tau=0.5)
    assert out.r_tau_m >= bad.r_tau_m > 6.0
    assert out.r_tau_m >= 0.99 * bad.r_tau_upper_m
    # both fit alike (equal nll): the answer holds the larger zone within two of its sds,
    # however sure of its small zone the paper model is
    alike = zm.merge(_paper(5.0, 0.5), paper_nll=10.0, zone=_zone(25.0, 3.0, 1.0), zone_nll=10.0, p_tau=0.5)
    assert alike.r_tau_m + 2.0 * alike.r_tau_std_m >= 25.0
    # the paper model clearly better: its answer stands (the zone does not inflate a good fit)
    good = zm.merge(_paper(20.0), paper_nll=0.0, zone=_zone(60.0, 20.0, 1.0), zone_nll=40.0, p_tau=0.5)
    assert abs(good.r_tau_m - 20.0) < 0.1
    assert zm.merge(_paper(20.0), 0.0, None, 0.5).r_tau_m == 20.0


def test_far_field_loss_on_every_vehicle_is_the_floor_not_a_zone() -> None:
    """1-3 % loss everywhere (the issue's phantoms near the target): the floor takes it; no zone
    is fitted from it."""
    rng = np.random.default_rng(5)
    pos = rng.uniform(-30.0, 30.0, (300, 2)) + np.array([300.0, 0.0])
    pm = rng.binomial(100, rng.uniform(0.01, 0.03, 300)) / 100
    z = zm.fit_zone(pos, pm, np.full(300, 100.0), "binomial", 0.5, np.array([300.0, 0.0]), 5.0)
    assert z is None
    assert 0.01 <= zm.floor_of(pm) <= zm.FLOOR_MAX
