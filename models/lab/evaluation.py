"""The pure part of ``antijam eval``: per-case errors, the table over distance bands, the checks.

A ``Result`` holds one estimator's per-case outcome on one noise model: the swarm's
distance to the jammer (centroid, m), the position error (m), the danger-radius error
``|r_tau - r_tau_true|`` (m), whether the case had any measured loss, and whether the
truth fell inside the estimator's stated 90% region. Errors and calibration are taken
over the informative cases only (where some vehicle measured loss; an estimator that
says "not informative" is not scored on a guess it did not make); the share of cases
without measured loss is reported beside them.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from models.lab.crb import inside_region, median_error_of
from models.estimator.likelihood import r_tau_from_s

# Distance bands (centroid to jammer, m): label, lower, upper.
BANDS: tuple[tuple[str, float, float], ...] = (("> 100", 100.0, np.inf), ("60-100", 60.0, 100.0), ("30-60", 30.0, 60.0), ("< 30", 0.0, 30.0))
# The out-of-distribution table's coarser bands (fewer cases per set).
OOD_BANDS: tuple[tuple[str, float, float], ...] = (("> 60", 60.0, np.inf), ("< 60", 0.0, 60.0))
NEAR_M = 60.0  # "within 60 m" of the must-show checks


@dataclass
class Result:
    """Per-case outcome of one estimator on one noise model (arrays of equal length)."""

    noise: str
    estimator: str
    distance_m: NDArray[np.float64]
    err_pos_m: NDArray[np.float64]
    err_r_tau_m: NDArray[np.float64]
    informative: NDArray[np.bool_]
    inside90: NDArray[np.bool_] | None  # None: the estimator states no uncertainty
    draws: int = 1  # entries per case (the bounds draw several errors per case)


@dataclass
class Row:
    """One line of the table."""

    noise: str
    band: str
    estimator: str
    cases: int
    pos_median_m: float
    pos_p90_m: float
    r_tau_median_m: float
    no_loss_share: float
    calibration90: float | None


def theta_result(
    noise: str, estimator: str, distance_m: NDArray, theta: NDArray, cov: NDArray | None,
    truth_xy: NDArray, truth_r_tau: NDArray, informative: NDArray, p_tau: float = 0.5, k: float = 1.0,
) -> Result:
    """A ``Result`` from fitted parameters (B, 3) (x, y, s) and their covariance (B, 3, 3)."""
    err = theta[:, :2] - truth_xy
    r_err = np.abs(r_tau_from_s(theta[:, 2], p_tau, k) - truth_r_tau)
    inside = None if cov is None else inside_region(err, cov[:, :2, :2])
    return Result(noise, estimator, distance_m, np.linalg.norm(err, axis=1), r_err, informative, inside)


def _stats(res: Result, sel: NDArray) -> Row | None:
    n = int(sel.sum()) // res.draws
    if n == 0:
        return None
    use = sel & res.informative
    pos, rr = res.err_pos_m[use], res.err_r_tau_m[use]
    med = lambda a, q=50: float(np.percentile(a, q)) if a.size else float("nan")  # noqa: E731
    cal = None if res.inside90 is None or not use.any() else float(np.mean(res.inside90[use]))
    return Row(res.noise, "", res.estimator, n, med(pos), med(pos, 90), med(rr), float(1.0 - res.informative[sel].mean()), cal)


def rows(results: list[Result], bands: tuple[tuple[str, float, float], ...] = BANDS) -> list[Row]:
    """The table: for each noise model, band and estimator (in the order given)."""
    out: list[Row] = []
    noises = list(dict.fromkeys(r.noise for r in results))
    for noise in noises:
        for label, lo, hi in bands:
            for res in (r for r in results if r.noise == noise):
                row = _stats(res, (res.distance_m >= lo) & (res.distance_m < hi))
                if row is not None:
                    row.band = label
                    out.append(row)
    return out


def near_median(res: Result, what: str = "pos", lo: float = 0.0, hi: float = NEAR_M) -> float:
    """Median error from ``lo`` to ``hi`` m of the jammer (default: within ``NEAR_M``; informative cases)."""
    sel = (res.distance_m >= lo) & (res.distance_m < hi) & res.informative
    arr = res.err_pos_m if what == "pos" else res.err_r_tau_m
    return float(np.median(arr[sel])) if sel.any() else float("nan")


def _fmt(v: float | None, digits: int = 1) -> str:
    if v is None:
        return "-"
    return "nan" if not np.isfinite(v) else f"{v:.{digits}f}"


def markdown(table: list[Row]) -> str:
    """The table as Markdown (the README's copy)."""
    head = "| noise | distance (m) | estimator | cases | pos. median (m) | pos. p90 (m) | r_tau median err (m) | no loss | in 90% region |"
    lines = [head, "|" + "---|" * 9]
    for r in table:
        cal = "-" if r.calibration90 is None else f"{100 * r.calibration90:.0f}%"
        lines.append(
            f"| {r.noise} | {r.band} | {r.estimator} | {r.cases} | {_fmt(r.pos_median_m)} | {_fmt(r.pos_p90_m)} | "
            f"{_fmt(r.r_tau_median_m)} | {100 * r.no_loss_share:.0f}% | {cal} |"
        )
    return "\n".join(lines)


def to_json(table: list[Row]) -> list[dict]:
    """Rows as plain dicts (NaN as None)."""
    out = []
    for r in table:
        d = asdict(r)
        out.append({k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()})
    return out


def ratio_check(mine: Result, ref: Result, limit: float = 0.90, lo: float = 0.0,
                hi: float = NEAR_M) -> list[tuple[str, float, float, bool]]:
    """From ``lo`` to ``hi`` m (default: within 60 m): (what, mine, reference, ok) for median
    position and r_tau errors, ok where mine <= ``limit`` x the reference's."""
    out = []
    for what in ("pos", "r_tau"):
        a, b = near_median(mine, what, lo, hi), near_median(ref, what, lo, hi)
        out.append((what, a, b, bool(a <= limit * b)))
    return out


def calibration_checks(res: Result, bands: tuple[tuple[str, float, float], ...] = BANDS,
                       lo: float = 0.85, hi: float = 0.95) -> list[tuple[str, float, bool]]:
    """(band, share of truths inside the stated 90% region, ok where it is in [lo, hi]) per band
    with informative cases."""
    out = []
    if res.inside90 is None:
        return out
    for label, b_lo, b_hi in bands:
        sel = (res.distance_m >= b_lo) & (res.distance_m < b_hi) & res.informative
        if sel.any():
            share = float(np.mean(res.inside90[sel]))
            out.append((label, share, bool(lo <= share <= hi)))
    return out


def bound_errors(
    distance_m: NDArray, cov_xy: NDArray, r_std: NDArray, rng: np.random.Generator, noise: str,
    informative: NDArray | None = None, name: str = "Cramér-Rao bound", draws: int = 16,
) -> Result:
    """The CRB as a ``Result``: errors an efficient unbiased estimator would make (Gaussian
    draws from the bound's covariance), scored on the same informative cases as the rest."""
    pos = median_error_of(cov_xy, rng, draws)
    rr = np.abs(rng.standard_normal((len(r_std), draws)) * np.asarray(r_std)[:, None]).reshape(-1)
    inf = np.ones(len(r_std), bool) if informative is None else np.asarray(informative, bool)
    return Result(noise, name, np.repeat(distance_m, draws), pos, rr, np.repeat(inf, draws), None, draws)
