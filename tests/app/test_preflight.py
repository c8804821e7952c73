"""Issue 18: a swarm the planner cannot serve is refused up front, with its reason."""
from __future__ import annotations

from gcs.app.preflight import refusal
from gcs.control.slots import HUNGARIAN_MAX_N
from models.world.scenario import Scenario


def _with(vehicles: int) -> Scenario:
    s = Scenario()
    return s.model_copy(update={"swarm": s.swarm.model_copy(update={"vehicles": vehicles})})


def test_a_swarm_above_the_planners_limit_is_refused_with_its_reason() -> None:
    why = refusal(_with(HUNGARIAN_MAX_N + 1))
    assert why is not None and why.startswith(f"refused: {HUNGARIAN_MAX_N + 1} vehicles") and "\n" not in why
    assert str(HUNGARIAN_MAX_N) in why


def test_the_largest_scenario_swarm_is_within_the_planners_limit() -> None:
    assert refusal(_with(250)) is None  # the scenario's own cap (250) is within it
