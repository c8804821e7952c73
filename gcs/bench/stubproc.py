"""The stub as a benchmark's counterpart: ``python -m sitl_stub`` in its own process on
free ports (``gcs.app.run``: the GCS never imports the stub), stopped by its pid."""
from __future__ import annotations

import json
import subprocess
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from gcs.app.run import free_port_block, start_stub, stop_stub
from models.world.scenario import Scenario

# Simulated seconds the benchmark scenario lasts (long: a fast stub must not run out).
BENCH_DURATION_S = 3600.0


def scenario(vehicles: int) -> Scenario:
    """The default scenario with ``vehicles`` vehicles (grid formation beyond 6)."""
    data = json.loads(Scenario().model_dump_json())
    data["swarm"]["vehicles"] = vehicles
    data["duration_s"] = BENCH_DURATION_S
    if vehicles > 6:
        data["swarm"]["formation"] = "grid"
    return Scenario.model_validate(data)


@contextmanager
def stub(vehicles: int, speed: float, extra: Sequence[str] = ()) -> Iterator[tuple[subprocess.Popen, int]]:
    """A running stub of ``vehicles`` at ``speed`` (``extra``: more ``antijam sitl`` options):
    (process, base port); killed on exit."""
    with tempfile.TemporaryDirectory() as tmp:
        scen = Path(tmp) / "scenario.json"
        scen.write_text(scenario(vehicles).model_dump_json(), encoding="utf-8")
        base = free_port_block(vehicles)
        proc = start_stub(scen, base, speed, Path(tmp) / "truth.json", extra)
        try:
            yield proc, base
        finally:
            stop_stub(proc, timeout_s=5.0)
