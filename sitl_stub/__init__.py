"""The SITL stub: simulated vehicles behind jammer-degraded MAVLink links.

``with sitl_stub.run(scenario, base_port=..., speed=...) as stub:`` serves the vehicles
in a background thread (``stub.ports``, ``stub.truth()``, ``stub.now()``);
``python -m sitl_stub`` (``antijam sitl``) serves them as a program.
"""
from __future__ import annotations

from sitl_stub.server import PortInUseError, Stub, run

__all__ = ["PortInUseError", "Stub", "run"]
