"""The jamming worlds (models.world.field, models.world.sinr): the paper's unchanged, the
SINR world's loss curve, its 50 % contour where asked, its shadowing's statistics, and the
zones the truth file and the report read."""
from __future__ import annotations

import math

import numpy as np
import pytest

from models.world import jamming, sinr
from models.world.field import CombinedField, PaperField, SinrField
from models.world.jamming import Jammer
from models.world.sinr import LinkBudget, ShadowField, SinrJammer

LINK = LinkBudget()
JXY = (150.0, 4.0)


def _sinr_field(r50: float = 25.0, sigma: float = 0.0, corr: float = 30.0, seed: int = 3) -> SinrField:
    tx = sinr.tx_for_r50(r50, JXY, LINK)
    return SinrField([SinrJammer(*JXY, tx, sigma, corr)], LINK, 0.5, seed)


def test_paper_field_gives_todays_numbers_exactly() -> None:
    js = [Jammer(150.0, 4.0, 0.966), Jammer(40.0, -30.0, 0.9, k=0.8)]
    f = PaperField(js, 0.5)
    rng = np.random.default_rng(0)
    pos, vel = rng.uniform(-50, 250, (200, 2)), rng.normal(0, 5, (200, 2))
    assert np.array_equal(f.loss(pos), jamming.disruption(pos, js))
    assert np.array_equal(f.rate(pos, vel), jamming.disruption_rate(pos, vel, js))
    assert np.allclose(f.clearance(pos), jamming.clearance(pos, js, 0.5), atol=1e-12)
    assert f.discs() == [(j.x, j.y, j.r_tau(0.5)) for j in js]
    assert f.contour_distance(np.array([[150.0 + js[0].r_tau(0.5), 4.0]]))[0] == pytest.approx(0.0, abs=1e-9)
    assert math.isinf(PaperField([], 0.5).clearance(pos)[0])


def test_sinr_loss_falls_with_distance_from_the_jammer_without_shadowing() -> None:
    f = _sinr_field(sigma=0.0)
    r = np.linspace(1.0, 70.0, 300)
    for ang in np.linspace(0.0, 2 * math.pi, 12, endpoint=False):
        pts = np.array(JXY) + r[:, None] * np.array([math.cos(ang), math.sin(ang)])
        p = f.loss(pts)
        assert np.all(np.diff(p) < 0), f"loss rises with distance along {math.degrees(ang):.0f} deg"
    assert f.loss(np.array(JXY)) > 0.99
    assert f.loss(np.array([0.0, 0.0])) < 1e-6  # at the GCS, far from the jammer


def test_nominal_50_percent_contour_is_r50_out() -> None:
    for r50 in (15.0, 25.0, 35.0):
        f = _sinr_field(r50=r50)
        d = math.hypot(*JXY)
        half = 2.0 * math.asin(0.5 * r50 / d)  # the point r50 from the jammer on the circle round the GCS
        a = math.atan2(JXY[1], JXY[0])
        for s in (-1, 1):
            pt = np.array([d * math.cos(a + s * half), d * math.sin(a + s * half)])
            assert math.dist(pt, JXY) == pytest.approx(r50)
            assert f.loss(pt) == pytest.approx(0.5, abs=1e-9)
        tx = f.jammers[0].tx_dbm
        assert sinr.r50_for_tx(tx, JXY, LINK) == pytest.approx(r50)


def test_loss_climbs_from_1_to_50_percent_within_about_20_m() -> None:
    """The issue's physics: with the default link a 25 m zone's 1 % edge is ~20 m further out."""
    f = _sinr_field(r50=25.0)
    r = np.linspace(25.0, 80.0, 2000)
    p = f.loss(np.array(JXY) + r[:, None] * np.array([0.0, 1.0]))  # across the route, not toward home
    r1 = r[np.argmax(p < 0.01)]
    assert 15.0 < r1 - 25.0 < 30.0


def test_tx_for_r50_refuses_a_jammer_beyond_the_links_reach() -> None:
    far = (sinr.link_range_m(0.5, LINK) * 1.1, 0.0)
    with pytest.raises(ValueError, match="lost"):
        sinr.tx_for_r50(25.0, far, LINK)


def test_shadowing_has_the_sigma_and_correlation_it_was_given() -> None:
    sigma, corr = 4.0, 30.0
    sh = ShadowField(sigma, corr, (11, 2))
    rng = np.random.default_rng(5)
    x = rng.uniform(-20_000, 20_000, (20_000, 2))
    v = sh(x)
    assert abs(v.mean()) < 0.15 * sigma
    assert v.std() == pytest.approx(sigma, rel=0.12)
    u = rng.normal(size=(len(x), 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for lag, want in ((corr, math.exp(-1.0)), (3.0 * corr, math.exp(-3.0)), (0.2 * corr, math.exp(-0.2))):
        c = np.corrcoef(v, sh(x + lag * u))[0, 1]
        assert c == pytest.approx(want, abs=0.1), f"correlation at {lag} m"


def test_shadowing_repeats_with_its_seed_and_differs_without() -> None:
    pts = np.random.default_rng(1).uniform(0, 300, (50, 2))
    a, b, c = ShadowField(3.0, 30.0, (7, 0)), ShadowField(3.0, 30.0, (7, 0)), ShadowField(3.0, 30.0, (8, 0))
    assert np.array_equal(a(pts), b(pts))
    assert not np.allclose(a(pts), c(pts))
    f1, f2 = _sinr_field(sigma=3.0, seed=7), _sinr_field(sigma=3.0, seed=7)
    assert np.array_equal(f1.loss(pts), f2.loss(pts))
    assert not np.allclose(f1.loss(pts), _sinr_field(sigma=3.0, seed=8).loss(pts))


def test_zone_clearance_and_discs_agree_with_the_loss() -> None:
    f = _sinr_field(r50=25.0, sigma=3.0, seed=4)
    rng = np.random.default_rng(2)
    pts = np.array(JXY) + rng.uniform(-90, 90, (4000, 2))
    p, c = f.loss(pts), f.clearance(pts)
    jammed = p > 0.5
    assert jammed.any() and (~jammed).any()
    assert np.all(c[jammed] <= 0.0), "a jammed point counted outside its zone"
    assert np.all(c[p < 0.45] > -0.3) or np.mean(c[p < 0.45] < 0) < 0.01  # star-polygon bays: rare
    (x, y, r), = f.discs()
    assert (x, y) == JXY
    assert np.all(np.hypot(pts[jammed, 0] - x, pts[jammed, 1] - y) <= r + 0.3)
    # on the contour the distance to it is ~0 (a bay the rays cannot see counts inside: a little more)
    edge = np.abs(f.contour_distance(pts[np.abs(p - 0.5) < 0.01]))
    assert len(edge) and np.mean(edge < 0.5) > 0.8 and np.all(edge < 3.0)


def test_sinr_rate_is_the_loss_along_the_path() -> None:
    f = _sinr_field(sigma=3.0)
    pos, vel = np.array([[120.0, 40.0], [170.0, -30.0]]), np.array([[8.0, -6.0], [0.0, 10.0]])
    dt = 0.01
    numeric = (f.loss(pos + vel * dt) - f.loss(pos - vel * dt)) / (2 * dt)
    assert np.allclose(f.rate(pos, vel), numeric, rtol=0.1, atol=1e-5)
    assert np.all(f.rate(pos, np.zeros_like(vel)) == 0.0)


def test_two_sinr_jammers_each_get_their_own_zone() -> None:
    j1 = SinrJammer(100.0, 0.0, sinr.tx_for_r50(20.0, (100.0, 0.0), LINK), 0.0, 30.0)
    j2 = SinrJammer(220.0, 10.0, sinr.tx_for_r50(30.0, (220.0, 10.0), LINK), 0.0, 30.0)
    f = SinrField([j1, j2], LINK, 0.5, 0)
    (_, _, r1), (_, _, r2) = f.discs()
    assert 20.0 < r1 < 30.0 and 30.0 < r2 < 45.0
    assert f.clearance(np.array([[160.0, 5.0]]))[0] > 5.0  # the gap between them is clear


def test_combined_field_is_independent_losses() -> None:
    paper = PaperField([Jammer(0.0, 0.0, 0.9)], 0.5)
    s = _sinr_field()
    both = CombinedField([paper, s], 0.5)
    pts = np.array([[5.0, 0.0], [150.0, 30.0], [80.0, 0.0]])
    assert np.allclose(both.loss(pts), 1 - (1 - paper.loss(pts)) * (1 - s.loss(pts)))
    assert both.discs() == paper.discs() + s.discs()
    assert np.allclose(both.clearance(pts), np.minimum(paper.clearance(pts), s.clearance(pts)))
