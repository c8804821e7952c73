"""The region scale's calibration (``models.lab.posterior_calibration``, ``models.estimator.region_scale``):
the scale a case needs, the quantile fit that widens where the split under-covered, the
group levels that lift a group the features cannot tell apart, the near blend's choice, and
the shipped file."""
from __future__ import annotations

import numpy as np

from models.estimator import region_scale
from models.lab.crb import CHI2_2_90, inside_region
from models.lab.posterior_calibration import BlendCases, fit_blend, group_fit, needed_ln_scale, quantile_fit


def test_the_needed_scale_is_the_smallest_that_holds_the_truth() -> None:
    cov = np.array([[[4.0, 0.0], [0.0, 1.0]]] * 3)
    err = np.array([[4.0 * np.sqrt(CHI2_2_90), 0.0],  # d2 = 4 x the 90% quantile (sd 2 m): needs c = 4
                    [0.0, 0.5 * np.sqrt(CHI2_2_90)],  # d2 = 1/4 of it: c = 1/4 is enough
                    [0.0, 0.0]])
    ln_c = needed_ln_scale(err, cov, np.zeros((3, 2, 2)))
    np.testing.assert_allclose(np.exp(ln_c[:2]), [4.0, 0.25], rtol=1e-6)
    assert ln_c[2] <= -11.0  # the truth at the answer: any region holds it
    for c, e in zip(np.exp(ln_c[:2]), err[:2]):  # and just inside it
        assert inside_region(e[None], 1.000001 * c * cov[:1])[0]
        assert not inside_region(e[None], 0.999 * c * cov[:1])[0]


def test_the_fit_widens_where_the_split_under_covered() -> None:
    """Cases with a feature at 1 need ln scales 4 larger than those at 0; one scale for all
    would under-cover them. The fit's region is wider for them and holds 90% of each."""
    rng = np.random.default_rng(0)
    x = rng.integers(0, 2, 4000).astype(float)
    y = 4.0 * x + rng.normal(0.0, 1.0, 4000)
    f = np.stack([np.ones_like(x), x], axis=1)
    one_scale = np.quantile(y, 0.9)
    assert np.mean(y[x == 1] <= one_scale) < 0.85 < 0.95 < np.mean(y[x == 0] <= one_scale)  # under and over
    b = quantile_fit(f, y)
    assert b[1] > 3.5  # wider where the feature says so
    for v in (0.0, 1.0):
        assert abs(np.mean(y[x == v] <= f[x == v] @ b) - 0.9) < 0.03


def test_group_levels_lift_a_group_the_features_cannot_tell_apart() -> None:
    """Two groups of cases that look alike (same feature distribution), one needing larger
    scales: one quantile covers the needy group at well under 90 %; the group levels lift it
    near 90 %, by widening the region for everybody."""
    rng = np.random.default_rng(1)
    n = 3000
    x = rng.normal(0.0, 1.0, 2 * n)
    group = np.repeat([0, 1], n)
    y = x + rng.normal(0.0, 0.5, 2 * n) + 1.5 * group
    f = np.stack([np.ones_like(x), x], axis=1)
    plain = quantile_fit(f, y)
    group_b = group_fit(f, y, group)
    cov_plain = np.mean(y[group == 1] <= f[group == 1] @ plain)
    cov_group = np.mean(y[group == 1] <= f[group == 1] @ group_b)
    assert cov_plain < 0.85
    assert cov_group > cov_plain + 0.03
    assert np.mean(y[group == 0] <= f[group == 0] @ group_b) >= 0.9  # the other group pays for it


def test_the_shipped_calibration_matches_the_features() -> None:
    """A feature list changed without refitting would leave the region silently unscaled."""
    models = region_scale.load()
    assert set(models) == {"window 20", "window 100", "lognormal"}
    for b_pos, b_s, low, high in models.values():
        assert len(b_pos) == len(b_s) == len(low) == len(high) == len(region_scale.FEATURES)
        assert np.all(low <= high)


def test_the_blend_fit_keeps_a_blend_only_where_it_beats_none() -> None:
    """Near cases whose GCN and likelihood answers err independently: their average halves the
    error, so the fit keeps a blend there; where the GCN's answer is the truth plus the fit's
    error (nothing to average out) it keeps none."""
    rng = np.random.default_rng(2)
    n = 4000
    truth = np.concatenate([rng.uniform(-50, 50, (n, 2)), np.full((n, 1), 20.0)], axis=1)
    centre = truth[:, :2] + rng.normal(0.0, 1.0, (n, 2)) * rng.uniform(5, 55, (n, 1)) / np.sqrt(2)
    dist = np.linalg.norm(truth[:, :2] - centre, axis=1)
    s_true = np.log(np.log(2.0) / truth[:, 2])
    theta = np.concatenate([truth[:, :2], s_true[:, None]], axis=1)
    e_ml = rng.normal(0.0, 1.0, (n, 3)) * [8.0, 8.0, 0.2]
    e_gcn = rng.normal(0.0, 1.0, (n, 3)) * [8.0, 8.0, 0.2]
    ls_err = np.stack([np.full(n, 12.0), np.full(n, 6.0)], axis=1)
    for gcn, keeps in ((theta + e_gcn, True), (theta + e_ml, False)):
        c = BlendCases(th_map=theta + e_ml, th_gcn=gcn, th_ml=theta + e_ml, w=np.ones(n), centre=centre, truth=truth,
                       ls_err=ls_err, distance_m=dist, p_tau=0.5, k=1.0)
        best, score, none_score = fit_blend(c)
        assert (best is not None) == keeps
        if keeps:
            assert 0.3 <= best[0] <= 0.7 and score < none_score - 0.05
