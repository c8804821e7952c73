"""The autopilot's personality: what its flight modes are called and numbered.

Every mode number the GCS sends or reads (``HEARTBEAT.custom_mode``, param 2 of
``MAV_CMD_DO_SET_MODE``) comes from one ``Autopilot`` object, so the mode keeper
(``gcs.fleet.modes``), the take-off, the uploader and the restart logic speak through
it and never write a literal mode number. Only ArduCopter is implemented
(ArduCopter/mode.h: AUTO 3, GUIDED 4, LOITER 5); PX4 packs main and sub modes into
``custom_mode`` differently, and would be a second instance here with its own encoding.
"""
from __future__ import annotations

from dataclasses import dataclass

from gcs.protocol.mission_types import DIALECT as M


@dataclass(frozen=True)
class Autopilot:
    """The custom modes the GCS uses on one kind of autopilot."""

    name: str
    auto: int  # flies the mission on board
    guided: int  # flies to where a GCS sends it (take-off, reposition)
    loiter: int  # holds where it is: an operator's hold

    def set_mode_params(self, mode: int) -> tuple[float, float]:
        """Params 1-2 of MAV_CMD_DO_SET_MODE for custom ``mode``."""
        return float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode)

    def mode_name(self, mode: int) -> str:
        return {self.auto: "AUTO", self.guided: "GUIDED", self.loiter: "LOITER"}.get(mode, str(mode))

    def flies_a_mission(self, custom_mode: int) -> bool:
        """Is a vehicle in this mode following a GCS's mission or commands?"""
        return custom_mode in (self.auto, self.guided)

    def holds(self, custom_mode: int) -> bool:
        """Is a vehicle in this mode held (LOITER), its mission waiting?"""
        return custom_mode == self.loiter

    def idles(self, custom_mode: int) -> bool:
        """Modes a vehicle with our mission is left idle in (a late reposition, a hold lifted
        by a retarget that could not send it a new mission, a resume whose AUTO failed)."""
        return custom_mode in (self.guided, self.loiter)


ARDUCOPTER = Autopilot("ArduCopter", auto=3, guided=4, loiter=5)
