"""The stub's simulated clock: simulated seconds run ``speed`` times faster than the wall clock.

The wall clock is injected (a callable returning seconds), so the loop and the tests
can drive the same code; ``speed = 1`` is real time.
"""
from __future__ import annotations

import time
from collections.abc import Callable


class SimClock:
    """Simulated time (s) since start, ``speed`` times the wall clock."""

    def __init__(self, speed: float = 1.0, wall: Callable[[], float] = time.monotonic) -> None:
        if not speed > 0:
            raise ValueError("speed must be > 0")
        self.speed = float(speed)
        self._wall = wall
        self._wall0 = wall()

    def now(self) -> float:
        """Simulated seconds since the clock started."""
        return (self._wall() - self._wall0) * self.speed

    def wall_delay(self, sim_s: float) -> float:
        """Wall seconds until ``sim_s`` simulated seconds from now have passed (>= 0)."""
        return max(0.0, sim_s / self.speed)
