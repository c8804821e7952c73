"""A short soak (5 simulated minutes at x50) of the GCS daemon against the stub: memory and
threads steady. The hour-long run: ``python -m tests.reliability.soak --sim-hours 1 --speed 50``."""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.reliability.helpers import record
from tests.reliability.soak import RSS_GROWTH_MAX, soak


@pytest.mark.reliability
def test_short_soak_memory_and_threads_steady(tmp_path: Path) -> None:
    row = soak(300.0, 50.0, tmp_path)
    record("soak", **row)
    assert row["threads_end"] == row["threads_start"], row
    assert row["rss_end_mib"] < row["rss_start_mib"] * (1 + RSS_GROWTH_MAX), row
