"""The tracker's sliding window of measurements, bounded in time and in size.

Each tick adds one snapshot's measurements (positions (N, 2) m, measured P (N,), the
objective's weights (N,)). The window keeps the ticks of the last ``window_s`` seconds
and hands the fit at most ``max_measurements`` of them: the newest ticks whole (up to
half the budget), older ticks thinned by a stride. Thinning drops measurements, it
does not reweight the rest, so the Fisher information of what is kept is the
information the fit really used and the stated covariance stays honest; a thousand
vehicles carry far more information than the fit needs. Each tick keeps the same
measurements as the window slides (the stride's offset is the tick's serial number),
so the warm-started fit sees a stable problem from tick to tick.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

# At most this many snapshots in the window whatever the tick rate.
MAX_TICKS = 1000
# Measurements handed to the fit at most (1,000 vehicles x 60 ticks would be 60,000).
MAX_MEASUREMENTS = 4000


@dataclass
class WindowTick:
    """One snapshot's measurements (finite ones only)."""

    t: float
    serial: int
    pos: NDArray[np.float64]  # (N, 2) m
    pm: NDArray[np.float64]  # (N,) measured P
    w: NDArray[np.float64]  # (N,) weights of the objective


class MeasurementWindow:
    """Ticks of the last ``window_s`` seconds; ``arrays()`` gives at most ``max_measurements``."""

    def __init__(self, window_s: float, max_measurements: int = MAX_MEASUREMENTS) -> None:
        self.window_s = window_s
        self.max_measurements = max(int(max_measurements), 1)
        self.clear()

    def clear(self) -> None:
        """Forget every tick."""
        self._ticks: deque[WindowTick] = deque(maxlen=MAX_TICKS)
        self._serial = 0

    def __len__(self) -> int:
        return len(self._ticks)

    @property
    def last_t(self) -> float | None:
        """Time (s) of the newest tick, None when empty."""
        return self._ticks[-1].t if self._ticks else None

    @property
    def raw_size(self) -> int:
        """Measurements held (before thinning)."""
        return sum(len(t.pm) for t in self._ticks)

    def push(self, t: float, pos: NDArray, pm: NDArray, w: NDArray) -> None:
        """Add a tick at time ``t`` (s) and drop those older than ``window_s``."""
        self._ticks.append(WindowTick(float(t), self._serial, pos, pm, w))
        self._serial += 1
        while self._ticks and self._ticks[0].t < t - self.window_s:
            self._ticks.popleft()

    def newest(self) -> tuple[NDArray, NDArray, NDArray]:
        """The newest tick as (1, N, 2), (1, N), (1, N) arrays."""
        last = self._ticks[-1]
        return last.pos[None], last.pm[None], last.w[None]

    def arrays(self) -> tuple[NDArray, NDArray, NDArray]:
        """The window as (1, M, 2), (1, M), (1, M) arrays, M <= ``max_measurements``."""
        parts = self._thinned()
        pos = np.concatenate([p[0] for p in parts])[None]
        pm = np.concatenate([p[1] for p in parts])[None]
        w = np.concatenate([p[2] for p in parts])[None]
        return pos, pm, w

    def _thinned(self) -> list[tuple[NDArray, NDArray, NDArray]]:
        """Newest ticks whole while they fit in half the budget; the older ones by a stride."""
        if self.raw_size <= self.max_measurements:
            return [(t.pos, t.pm, t.w) for t in self._ticks]
        ticks = list(self._ticks)[::-1]  # newest first
        whole, used = 0, 0
        while whole < len(ticks) and (whole == 0 or used + len(ticks[whole].pm) <= self.max_measurements // 2):
            used += len(ticks[whole].pm)
            whole += 1
        rest = sum(len(t.pm) for t in ticks[whole:])
        stride = max(1, int(np.ceil(rest / max(self.max_measurements - used, 1))))
        out = [(t.pos, t.pm, t.w) for t in ticks[:whole]]
        for t in ticks[whole:]:
            sel = slice(t.serial % stride, None, stride)
            out.append((t.pos[sel], t.pm[sel], t.w[sel]))
        return out
