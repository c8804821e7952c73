"""One problem, one jammer: ``models.estimator.likelihood``'s objective and Levenberg-Marquardt fit
without the batch axis, for the hot path of a single snapshot (``antijam estimate``).

The numbers are those of ``likelihood.objective`` / ``likelihood.fit`` with one jammer and
no prior (tested equal to 1e-8): the same damping, acceptance and stopping rules. What
differs is the cost. With a batch of one, numpy's per-call overhead (~1 us a ufunc,
~7 us a 3x3 ``solve``) is most of the time, so:

- up to ``SMALL_M`` measurements the objective runs on Python floats in one loop over the
  measurements (a six-vehicle evaluation: ~6 us instead of ~25 us); above it, on numpy
  arrays of shape (M,);
- the 3x3 solve and inverse are closed-form (cofactors), on Python floats;
- the measurement arrays are converted once per fit, not per iteration.

Parameters as in ``models.estimator.likelihood``: (x, y, s) with s = ln(beta), A = exp(-beta).
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from models.world.jamming import P_EPS
from models.estimator.likelihood import MAX_RANGE_M, S_MAX, S_MIN, covariance

# Up to this many measurements the objective loops over Python floats (cheaper than
# numpy's per-call overhead; the two cost the same near 25 measurements).
SMALL_M = 24
_P_HI = 1.0 - P_EPS

Grad = tuple[float, float, float]
Sym3 = tuple[float, float, float, float, float, float]  # (a00, a01, a02, a11, a12, a22)


class OneProblem:
    """One jammer's measurements, prepared once: pos (M, 2) m, pm (M,) measured P, w (M,)
    weights (packets for ``binomial``, 1/var(ln p) for ``loggauss``, 0: missing)."""

    __slots__ = ("binomial", "k", "small", "px", "py", "pm", "w", "lpm", "center", "used")

    def __init__(self, pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float = 1.0) -> None:
        self.binomial, self.k = kind == "binomial", float(k)
        wsum = max(float(w.sum()), 1e-300)
        cx, cy = (w @ pos) / wsum
        self.center = (float(cx), float(cy))
        keep = w != 0  # a zero weight contributes nothing (missing, or ln 0)
        self.used = int(np.count_nonzero(keep))  # measurements the likelihood uses
        pos, pm, w = pos[keep], pm[keep], w[keep]
        lpm = np.log(np.maximum(pm, P_EPS))
        self.small = pm.size <= SMALL_M
        if self.small:
            self.px, self.py = pos[:, 0].tolist(), pos[:, 1].tolist()
            self.pm, self.w, self.lpm = pm.tolist(), w.tolist(), lpm.tolist()
        else:
            self.px, self.py, self.pm, self.w, self.lpm = pos[:, 0].copy(), pos[:, 1].copy(), pm, w, lpm

    def evaluate(self, x: float, y: float, s: float) -> tuple[float, Grad, Sym3]:
        """Negative log-likelihood, its gradient and the Fisher information's upper triangle."""
        if self.small:
            return self._evaluate_floats(x, y, s)
        return self._evaluate_arrays(x, y, s)

    def _evaluate_floats(self, x: float, y: float, s: float) -> tuple[float, Grad, Sym3]:
        beta, k, binomial = math.exp(s), self.k, self.binomial
        exp, log, log1p, sqrt = math.exp, math.log, math.log1p, math.sqrt
        nll = g0 = g1 = g2 = f00 = f01 = f02 = f11 = f12 = f22 = 0.0
        for xi, yi, mi, wi, li in zip(self.px, self.py, self.pm, self.w, self.lpm):
            dx, dy = xi - x, yi - y
            r = sqrt(dx * dx + dy * dy)
            if r < 1e-6:
                r = 1e-6
            p = k * exp(-beta * r)
            if p < P_EPS:
                p = P_EPS
            elif p > _P_HI:
                p = _P_HI
            a = beta / r
            j0, j1, j2 = a * dx, a * dy, -beta * r  # d ln P / d (x, y, s)
            if binomial:
                q = 1.0 - p
                nll -= wi * (mi * log(p) + (1.0 - mi) * log1p(-p))
                c, fw = wi * (mi - p) / q, wi * p / q
            else:
                lres = li - log(p)
                c, fw = wi * lres, wi
                nll += 0.5 * c * lres
            g0 -= c * j0
            g1 -= c * j1
            g2 -= c * j2
            h0, h1, h2 = fw * j0, fw * j1, fw * j2
            f00 += h0 * j0
            f01 += h0 * j1
            f02 += h0 * j2
            f11 += h1 * j1
            f12 += h1 * j2
            f22 += h2 * j2
        return nll, (g0, g1, g2), (f00, f01, f02, f11, f12, f22)

    def nll(self, x: float, y: float, s: float) -> float:
        """``evaluate(x, y, s)[0]`` without the gradient and information (the same arithmetic,
        so the same value; half the cost): the ridge's and the mirror image's likelihoods."""
        if not self.small:
            return self._evaluate_arrays(x, y, s)[0]
        beta, k = math.exp(s), self.k
        exp, log, log1p, sqrt = math.exp, math.log, math.log1p, math.sqrt
        nll = 0.0
        for xi, yi, mi, wi, li in zip(self.px, self.py, self.pm, self.w, self.lpm):
            dx, dy = xi - x, yi - y
            r = sqrt(dx * dx + dy * dy)
            if r < 1e-6:
                r = 1e-6
            p = k * exp(-beta * r)
            if p < P_EPS:
                p = P_EPS
            elif p > _P_HI:
                p = _P_HI
            if self.binomial:
                nll -= wi * (mi * log(p) + (1.0 - mi) * log1p(-p))
            else:
                lres = li - log(p)
                nll += 0.5 * (wi * lres) * lres
        return nll

    def _evaluate_arrays(self, x: float, y: float, s: float) -> tuple[float, Grad, Sym3]:
        dx, dy = self.px - x, self.py - y
        r = np.maximum(np.sqrt(dx * dx + dy * dy), 1e-6)
        beta = math.exp(s)
        p = np.minimum(np.maximum(self.k * np.exp(-beta * r), P_EPS), _P_HI)
        wj = np.empty((3, r.size))
        br = beta / r
        wj[0], wj[1], wj[2] = br * dx, br * dy, -beta * r
        w, pm = self.w, self.pm
        if self.binomial:
            q = 1.0 - p
            nll = -float(w @ (pm * np.log(p) + (1.0 - pm) * np.log1p(-p)))
            c, fw = w * (pm - p) / q, w * p / q
        else:
            lres = self.lpm - np.log(p)
            c, fw = w * lres, w
            nll = 0.5 * float(c @ lres)
        g = (-(wj @ c)).tolist()
        f = ((wj * fw) @ wj.T).ravel().tolist()
        return nll, (g[0], g[1], g[2]), (f[0], f[1], f[2], f[4], f[5], f[8])

    def clamp(self, x: float, y: float, s: float) -> tuple[float, float, float]:
        """``likelihood._clamp``: s within bounds, the position within MAX_RANGE_M of the centre."""
        s = min(max(s, S_MIN), S_MAX)
        cx, cy = self.center
        ox, oy = x - cx, y - cy
        dist = math.sqrt(ox * ox + oy * oy)
        if dist > MAX_RANGE_M:
            f = MAX_RANGE_M / dist
            x, y = cx + ox * f, cy + oy * f
        return x, y, s


def _cofactors(a: Sym3) -> tuple[float, Sym3]:
    """Determinant and the cofactor matrix (upper triangle) of a symmetric 3x3."""
    a00, a01, a02, a11, a12, a22 = a
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    return a00 * c00 + a01 * c01 + a02 * c02, (c00, c01, c02, c11, c12, c22)


def _full(a: Sym3) -> NDArray[np.float64]:
    a00, a01, a02, a11, a12, a22 = a
    return np.array([[a00, a01, a02], [a01, a11, a12], [a02, a12, a22]])


def _solve(a: Sym3, b: Grad) -> Grad:
    """a^-1 b by cofactors; numpy's least squares where a is numerically singular."""
    det, (c00, c01, c02, c11, c12, c22) = _cofactors(a)
    if not abs(det) > 1e-13 * abs(a[0] * a[3] * a[5]):
        x = np.linalg.lstsq(_full(a), np.array(b), rcond=None)[0].tolist()
        return x[0], x[1], x[2]
    b0, b1, b2 = b
    return ((c00 * b0 + c01 * b1 + c02 * b2) / det, (c01 * b0 + c11 * b1 + c12 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det)


def covariance_one(fisher: NDArray) -> NDArray[np.float64]:
    """``likelihood.covariance`` of one (3, 3) Fisher information, by cofactors."""
    f = fisher
    reg = max(float(max(f[0, 0], f[1, 1], f[2, 2])), 1e-30) * 1e-12 + 1e-12
    a = (f[0, 0] + reg, f[0, 1], f[0, 2], f[1, 1] + reg, f[1, 2], f[2, 2] + reg)
    det, c = _cofactors(a)
    if not abs(det) > 1e-13 * abs(a[0] * a[3] * a[5]):
        return covariance(fisher)
    return _full(c) / det


class PriorOne:
    """A Gaussian prior on (x, y, s) for ``fit_one``: ``likelihood.Prior`` of one problem
    (mean (3,), precision (3, 3)) on Python floats."""

    __slots__ = ("mean", "prec")

    def __init__(self, mean: NDArray | Grad, precision: NDArray | Sym3) -> None:
        self.mean = tuple(float(v) for v in mean)
        p = precision
        if isinstance(p, tuple):  # already the upper triangle (``Sym3``)
            self.prec = tuple(float(v) for v in p)
            return
        self.prec = (float(p[0, 0]), float(p[0, 1]), float(p[0, 2]), float(p[1, 1]), float(p[1, 2]), float(p[2, 2]))

    def add(self, x: float, y: float, s: float, nll: float, g: Grad, f: Sym3) -> tuple[float, Grad, Sym3]:
        """The objective's terms plus the prior's (``Prior.terms``)."""
        d0, d1, d2 = x - self.mean[0], y - self.mean[1], s - self.mean[2]
        p00, p01, p02, p11, p12, p22 = self.prec
        q0, q1, q2 = p00 * d0 + p01 * d1 + p02 * d2, p01 * d0 + p11 * d1 + p12 * d2, p02 * d0 + p12 * d1 + p22 * d2
        nll += 0.5 * (d0 * q0 + d1 * q1 + d2 * q2)
        return nll, (g[0] + q0, g[1] + q1, g[2] + q2), (f[0] + p00, f[1] + p01, f[2] + p02, f[3] + p11, f[4] + p12,
                                                       f[5] + p22)


def fit_one(theta0: NDArray, pos: NDArray, pm: NDArray, w: NDArray, kind: str, k: float = 1.0,
            iters: int = 20, lam0: float = 1e-2, tol: float = 1e-7,
            prior: PriorOne | None = None, problem: OneProblem | None = None) -> tuple[NDArray, float, NDArray]:
    """``likelihood.fit`` for one problem and one jammer: theta0 (3,) as (x, y, s) ->
    theta (3,), nll, Fisher information (3, 3); with ``prior`` the posterior's (MAP), as
    ``fit`` with a ``likelihood.Prior``. ``problem``: the same data already prepared."""
    prob = problem if problem is not None else OneProblem(pos, pm, w, kind, k)
    x, y, s = prob.clamp(float(theta0[0]), float(theta0[1]), float(theta0[2]))
    evaluate = prob.evaluate if prior is None else (lambda a, b, c: prior.add(a, b, c, *prob.evaluate(a, b, c)))
    nll, g, f = evaluate(x, y, s)
    lam = lam0
    for _ in range(iters):
        f00, f01, f02, f11, f12, f22 = f
        d0, d1, d2 = _solve((f00 + lam * (f00 + 1e-9), f01, f02, f11 + lam * (f11 + 1e-9), f12,
                             f22 + lam * (f22 + 1e-9)), g)
        cx, cy, cs = prob.clamp(x - d0, y - d1, s - d2)
        n2, g2, f2 = evaluate(cx, cy, cs)
        ok = n2 < nll
        gain = nll - n2 if ok else 0.0
        if ok:
            x, y, s, nll, g, f = cx, cy, cs, n2, g2, f2
        lam = min(max(lam * 0.3 if ok else lam * 10.0, 1e-7), 1e7)
        if gain <= tol * (abs(nll) + 1e-9) and (ok or lam > 1e3):
            break
    return np.array([x, y, s]), nll, _full(f)


def deviance_one(nll: float, pm: NDArray, w: NDArray, kind: str) -> float:
    """``likelihood.deviance`` at a fit, from its nll (no model evaluation)."""
    if kind != "binomial":
        return 2.0 * nll
    q = np.minimum(np.maximum(pm, P_EPS), _P_HI)
    return 2.0 * (nll + float(w @ (pm * np.log(q) + (1.0 - pm) * np.log1p(-q))))


# The 3x3 helpers on floats, for ``models.estimator.posterior_one``.
cofactors3, full3, solve3 = _cofactors, _full, _solve
