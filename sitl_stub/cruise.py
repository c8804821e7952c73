"""How fast a vehicle flies between waypoints: its cruise parameter and DO_CHANGE_SPEED,
as ArduCopter and PX4 keep them (sources: docs/sources/cruise-speed.md).

The vehicle boots with its cruise parameter at the scenario's ``swarm.speed_mps``
(ArduCopter ``WPNAV_SPEED``, cm/s, stock default 1000 = 10 m/s; PX4 ``MPC_XY_CRUISE``,
m/s, stock default 5) and flies that unless told otherwise:

- ``MAV_CMD_DO_CHANGE_SPEED`` (COMMAND_LONG/INT, param 1 speed type, param 2 m/s), or the
  same as a mission item, changes the speed at once.
  ArduCopter (GCS_Mavlink.cpp ``handle_MAV_CMD_DO_CHANGE_SPEED``): param 2 not positive is
  DENIED; types 0 (air) and 1 (ground) set the horizontal speed, 2/3 (climb/descent) are
  accepted and change nothing here (the stub's climb rates are fixed), others DENIED; only a
  mode that navigates (AUTO, GUIDED, RTL) takes it, any other answers FAILED. The speed
  holds until the mode changes: entering AUTO, GUIDED or RTL starts again from
  ``WPNAV_SPEED`` (mode_auto.cpp ``ModeAuto::init``: ``wp_and_spline_init`` and
  ``desired_speed_override = {0, 0, 0}``), so a mission that must fly slower carries its
  own DO_CHANGE_SPEED item, or the ground station sends the command after the mode change.
  A mission item with a speed not positive is ignored (``do_change_speed``).
  PX4 (navigator_main.cpp): always ACCEPTED; param 2 > 0 sets the cruising speed, anything
  else resets it to ``MPC_XY_CRUISE``; it holds across modes (the navigator keeps it). A
  DO_REPOSITION sets it likewise from its param 1 (``Px4Autopilot.reposition_speed``);
  ArduCopter's ignores param 1.
- PARAM_SET of the cruise parameter changes the default; it takes effect in flight unless a
  DO_CHANGE_SPEED is in force (AC_WPNav ``_check_wp_speed_change``).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

from gcs.protocol.mission import DIALECT as M

if TYPE_CHECKING:
    from sitl_stub.world import World

MAX_SPEED_MPS = 50.0
MIN_SPEED_MPS = 0.1  # WPNAV_SPEED's floor, 10 cm/s (AC_WPNav WPNAV_WP_SPEED_MIN_CMS)
HORIZONTAL, CLIMB_DESCENT = (0, 1), (2, 3)  # SPEED_TYPE: airspeed, groundspeed; climb, descent


class Cruise:
    """The cruise speed of vehicle ``index`` in ``world`` (its ``speed`` limit, m/s)."""

    def __init__(self, world: World, index: int, param_name: str, param_scale: float, persists: bool) -> None:
        self.world, self.i = world, index
        self.param_name = param_name  # as the autopilot names it: WPNAV_SPEED or MPC_XY_CRUISE
        self.param_scale = param_scale  # parameter units per m/s (WPNAV_SPEED is cm/s)
        self.persists = persists  # PX4: a commanded speed survives mode changes
        self.default_mps = _clamp(float(world.speed[index]))
        self.override_mps: float | None = None
        self._apply()

    @property
    def speed_mps(self) -> float:
        """The horizontal speed flown now (m/s)."""
        return float(self.world.speed[self.i])

    def param_value(self) -> float:
        """The cruise parameter in its own units."""
        return self.default_mps * self.param_scale

    def set_param(self, value: float) -> None:
        """PARAM_SET of the cruise parameter: the new default, flown now unless overridden."""
        self.default_mps = _clamp(value / self.param_scale)
        self._apply()

    def command(self, speed_type: float, speed_mps: float, navigating: bool) -> int:
        """MAV_CMD_DO_CHANGE_SPEED as a command; the MAV_RESULT."""
        if self.persists:  # PX4's navigator
            self.override_mps = _clamp(speed_mps) if math.isfinite(speed_mps) and speed_mps > 0 else None
            self._apply()
            return M.MAV_RESULT_ACCEPTED
        if not (math.isfinite(speed_mps) and speed_mps > 0):
            return M.MAV_RESULT_DENIED
        kind = int(speed_type) if math.isfinite(speed_type) else -1
        if kind not in HORIZONTAL + CLIMB_DESCENT:
            return M.MAV_RESULT_DENIED
        if not navigating:
            return M.MAV_RESULT_FAILED
        if kind in HORIZONTAL:
            self.override_mps = _clamp(speed_mps)
            self._apply()
        return M.MAV_RESULT_ACCEPTED

    def mission_item(self, speed_type: float, speed_mps: float) -> None:
        """A DO_CHANGE_SPEED mission item, reached in AUTO."""
        if self.persists:
            self.command(speed_type, speed_mps, True)
        elif math.isfinite(speed_mps) and speed_mps > 0 and (not math.isfinite(speed_type) or int(speed_type) in HORIZONTAL):
            self.override_mps = _clamp(speed_mps)
            self._apply()

    def mode_entered(self) -> None:
        """A navigating mode was entered: ArduCopter starts again from WPNAV_SPEED."""
        if not self.persists:
            self.override_mps = None
            self._apply()

    def _apply(self) -> None:
        self.world.speed[self.i] = self.override_mps if self.override_mps is not None else self.default_mps


def _clamp(speed_mps: float) -> float:
    return min(max(float(speed_mps), MIN_SPEED_MPS), MAX_SPEED_MPS) if math.isfinite(speed_mps) else MIN_SPEED_MPS
