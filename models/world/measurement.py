"""How a vehicle measures its own disruption P: the noise models of the stub's radios.

A real radio knows P only as the share of packets it lost over a recent window; the
stub reports exactly that (NAMED_VALUE_FLOAT ``JAM_P``, see docs/MAVLINK.md), and the
training data set draws its noise from the same functions, so the estimator is
trained on what it will be fed.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

KINDS = ("window", "lognormal", "exact")


def measure_p(
    p_true: ArrayLike,
    rng: np.random.Generator,
    kind: str = "window",
    window_packets: int = 100,
    lognormal_sigma: float = 0.1,
) -> NDArray[np.float64]:
    """One noisy measurement of P per entry of ``p_true``.

    ``window``: lost packets out of ``window_packets`` (binomial), divided by the window.
    ``lognormal``: ``p * exp(N(0, sigma))``, kept below 1. ``exact``: the true value.
    """
    p = np.clip(np.asarray(p_true, dtype=float), 0.0, 1.0)
    if kind == "window":
        return rng.binomial(window_packets, p) / float(window_packets)
    if kind == "lognormal":
        return np.minimum(p * np.exp(rng.normal(0.0, lognormal_sigma, size=p.shape)), 1.0 - 1e-9)
    if kind == "exact":
        return p.copy()
    raise ValueError(f"unknown measurement kind {kind!r}; known: {', '.join(KINDS)}")


def p_variance(p: ArrayLike, kind: str = "window", window_packets: int = 100, lognormal_sigma: float = 0.1) -> NDArray[np.float64]:
    """Variance of one measurement around P (for weighting fits): p(1-p)/n, or (sigma p)^2."""
    p = np.clip(np.asarray(p, dtype=float), 0.0, 1.0)
    if kind == "window":
        return p * (1.0 - p) / float(window_packets)
    if kind == "lognormal":
        return (lognormal_sigma * p) ** 2
    return np.zeros_like(p)


# The GCS and the training data both take dP/dt as the difference of two measurements
# about this far apart (s): one measurement window is too noisy to differentiate.
RATE_DT_S = 1.0


def rate_from_history(p_now: ArrayLike, p_then: ArrayLike, dt_s: float) -> NDArray[np.float64]:
    """dP/dt (1/s) from two measurements of P taken ``dt_s`` seconds apart (now - then).

    This is the one definition of the measured rate: the GCS feeds the estimator what this
    returns for each vehicle's newest P and its P from about ``RATE_DT_S`` ago, and the data
    set draws both P values with independent noise, never the true derivative.
    """
    if not dt_s > 0:
        raise ValueError("dt_s must be > 0")
    return (np.asarray(p_now, dtype=float) - np.asarray(p_then, dtype=float)) / float(dt_s)
