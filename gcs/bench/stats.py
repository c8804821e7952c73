"""Timing summaries and the reference workload every benchmark is read against.

The machine this runs on is shared and noisy, so each figure comes with a baseline
measured in the same run: ``reference_ms`` times a fixed numpy/Python workload, and a
tick or a parse rate can be quoted in units of it (a slower or busier machine slows
both alike).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

# The reference workload: this many small numpy operations (no BLAS: its threads would vary).
REFERENCE_OPS = 400


def summary(samples_ms: Sequence[float]) -> dict[str, float]:
    """Median, p99, mean and max of timings (ms); zeros when there are none."""
    a = np.asarray(samples_ms, dtype=float)
    if a.size == 0:
        return {"median": 0.0, "p99": 0.0, "mean": 0.0, "max": 0.0, "n": 0}
    return {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)), 4),
            "mean": round(float(a.mean()), 4), "max": round(float(a.max()), 4), "n": int(a.size)}


def _reference_once(x: np.ndarray) -> float:
    acc = 0.0
    for i in range(REFERENCE_OPS):
        acc += float(np.hypot(x[i % 64], x[(i + 1) % 64]).sum())
    return acc


def reference_ms(repeats: int = 15) -> float:
    """Median wall time (ms) of the fixed reference workload, measured now."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, 32))
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _reference_once(x)
        out.append((time.perf_counter() - t0) * 1e3)
    return round(float(np.median(out)), 4)


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """Run ``fn`` once: (wall ms, this thread's CPU ms)."""
    w0, c0 = time.perf_counter(), time.thread_time()
    fn()
    return (time.perf_counter() - w0) * 1e3, (time.thread_time() - c0) * 1e3
