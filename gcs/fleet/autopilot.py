"""The autopilot's personality: what its flight modes are numbered, and how it is flown.

Every mode number the GCS sends or reads (``HEARTBEAT.custom_mode``, params 2-3 of
``MAV_CMD_DO_SET_MODE``) comes from one ``Autopilot`` object, so the mode keeper
(``gcs.fleet.modes``), the take-off, the uploader and the restart logic speak through
it and never write a literal mode number. Which one a vehicle gets is read from its
``HEARTBEAT.autopilot`` (``for_heartbeat``): a mixed swarm is one swarm, each vehicle
told in its own autopilot's numbers.

- ``ARDUCOPTER`` (ArduCopter/mode.h: AUTO 3, GUIDED 4, LOITER 5; custom mode in param 2):
  mission item 0 is home and flight starts at item 1; NAV_TAKEOFF's param 7 and a
  reposition's altitude are relative to home.
- ``PX4`` (src/modules/commander/px4_custom_mode.h: ``custom_mode = main << 16 | sub << 24``,
  DO_SET_MODE param 2 the main mode and param 3 the sub mode, Commander.cpp
  ``handle_command``): AUTO (4) with MISSION 4 flies the mission, LOITER 3 (Hold) is both
  where a GCS-directed vehicle waits (after take-off, after a DO_REPOSITION with the
  change-mode flag) and the operator's hold; every item from 0 is flown (no home slot);
  NAV_TAKEOFF's param 7 is AMSL (navigator_main.cpp, takeoff.cpp), and so is a
  DO_REPOSITION's altitude, sent in MAV_FRAME_GLOBAL_INT.
Anything else (MAV_AUTOPILOT_GENERIC, as MAVSDK acting as a vehicle sends) gets no
personality: it is not taken off (an alert says why); see deploy/REAL-VEHICLES.md.
"""
from __future__ import annotations

from dataclasses import dataclass

from gcs.protocol.mission_types import DIALECT as M


@dataclass(frozen=True)
class Autopilot:
    """The custom modes the GCS uses on one kind of autopilot, and its conventions."""

    name: str
    mav_autopilot: int  # HEARTBEAT.autopilot (MAV_AUTOPILOT_*)
    auto: int  # flies the mission on board
    guided: int  # flies to where a GCS sends it (take-off, reposition)
    loiter: int  # holds where it is: an operator's hold
    names: tuple[tuple[int, str], ...] = ()  # every mode number it shows, for alerts
    first_waypoint: int = 1  # the seq of a mission's first waypoint (ArduPilot's item 0 is home)
    amsl: bool = False  # NAV_TAKEOFF param 7 and a reposition's altitude are AMSL, not above home
    px4_packing: bool = False  # custom mode = main << 16 | sub << 24 (params 2, 3)
    climbing: tuple[int, ...] = ()  # modes it takes off in by itself (PX4 AUTO.TAKEOFF)

    def set_mode_params(self, mode: int) -> tuple[float, float, float]:
        """Params 1-3 of MAV_CMD_DO_SET_MODE for custom ``mode``."""
        base = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.px4_packing:
            return base, float((mode >> 16) & 0xFF), float((mode >> 24) & 0xFF)
        return base, float(mode), 0.0

    def mode_name(self, mode: int) -> str:
        return dict(self.names).get(mode, str(mode))

    def flies_a_mission(self, custom_mode: int) -> bool:
        """Is a vehicle in this mode following a GCS's mission or commands?"""
        return custom_mode in (self.auto, self.guided, *self.climbing)

    def holds(self, custom_mode: int) -> bool:
        """Is a vehicle in this mode held (LOITER), its mission waiting?"""
        return custom_mode == self.loiter

    def idles(self, custom_mode: int) -> bool:
        """Modes a vehicle with our mission is left idle in (a late reposition, a hold lifted
        by a retarget that could not send it a new mission, a resume whose AUTO failed)."""
        return custom_mode in (self.guided, self.loiter)

    def waypoint_seq(self, k: int) -> int:
        """The mission seq of waypoint ``k`` (0-based)."""
        return self.first_waypoint + k

    def as_home_first(self, seq: int) -> int:
        """A seq the vehicle reports, in the numbering where item 0 is home (the controller's)."""
        return seq if seq < 0 else seq - self.first_waypoint + 1

    def command_alt(self, alt_m: float, ground_amsl_m: float) -> float:
        """The altitude to put in NAV_TAKEOFF / DO_REPOSITION for ``alt_m`` above home."""
        return alt_m + ground_amsl_m if self.amsl else alt_m

    def reposition_frame(self) -> int:
        return M.MAV_FRAME_GLOBAL_INT if self.amsl else M.MAV_FRAME_GLOBAL_RELATIVE_ALT


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4's custom mode for ``main``/``sub`` (px4_custom_mode.h's union on little-endian)."""
    return (main << 16) | (sub << 24)


ARDUCOPTER = Autopilot("ArduCopter", M.MAV_AUTOPILOT_ARDUPILOTMEGA, auto=3, guided=4, loiter=5,
                       names=((3, "AUTO"), (4, "GUIDED"), (5, "LOITER"), (6, "RTL"), (9, "LAND")))
# PX4 main modes: POSCTL 3, AUTO 4, OFFBOARD 6; AUTO sub modes: TAKEOFF 2, LOITER 3, MISSION 4, RTL 5, LAND 6.
PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = px4_mode(4, 2), px4_mode(4, 3), px4_mode(4, 4)
PX4_AUTO_RTL, PX4_AUTO_LAND, PX4_POSCTL = px4_mode(4, 5), px4_mode(4, 6), px4_mode(3)
PX4 = Autopilot("PX4", M.MAV_AUTOPILOT_PX4, auto=PX4_AUTO_MISSION, guided=PX4_AUTO_LOITER, loiter=PX4_AUTO_LOITER,
                names=((PX4_AUTO_MISSION, "AUTO.MISSION"), (PX4_AUTO_LOITER, "AUTO.LOITER"),
                       (PX4_AUTO_TAKEOFF, "AUTO.TAKEOFF"), (PX4_AUTO_RTL, "AUTO.RTL"), (PX4_AUTO_LAND, "AUTO.LAND"),
                       (PX4_POSCTL, "POSCTL")),
                first_waypoint=0, amsl=True, px4_packing=True, climbing=(PX4_AUTO_TAKEOFF,))
PERSONALITIES = {ap.mav_autopilot: ap for ap in (ARDUCOPTER, PX4)}


def for_heartbeat(mav_autopilot: int | None) -> Autopilot | None:
    """The personality of a vehicle whose HEARTBEAT says ``mav_autopilot``; None: not flown."""
    return PERSONALITIES.get(mav_autopilot) if mav_autopilot is not None else None
