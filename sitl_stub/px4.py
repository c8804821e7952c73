"""One vehicle's flight logic as PX4 shows it to a ground station (``Px4Autopilot``).

The same world and mission execution as the ArduCopter personality (``autopilot.py``),
with PX4's rules, read from PX4-Autopilot's sources (docs/sources/px4-behaviour.md):

- custom modes ``main << 16 | sub << 24`` (src/modules/commander/px4_custom_mode.h);
  DO_SET_MODE gives main in param 2 and sub in param 3, AUTO with sub 0 is AUTO.MISSION,
  an unknown AUTO sub mode is refused, an unknown main mode is accepted and changes
  nothing (Commander.cpp ``handle_command``); refusals are TEMPORARILY_REJECTED;
- a mode that cannot run is refused, and arming in it too: AUTO.MISSION without a
  mission ("No mission available", modeCheck.cpp), the manual modes without RC (the stub
  has none), OFFBOARD without setpoints; AUTO.RTL and AUTO.LAND prevent arming
  (mode_requirements.cpp); it boots in AUTO.LOITER (COM_FLTMODE_BOOT);
- NAV_TAKEOFF switches to AUTO.TAKEOFF; param 7 is AMSL, NaN meaning the current
  altitude + MIS_TAKEOFF_ALT (2.5 m), below the current altitude clamped to it
  (navigator/takeoff.cpp); at the altitude it holds in AUTO.LOITER;
- missions are flown from item 0 (no home slot); AUTO.MISSION via DO_SET_MODE or
  MISSION_START (which also arms; DENIED with no mission);
- DO_REPOSITION only with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (else UNSUPPORTED), then
  AUTO.LOITER at the point; its altitude AMSL in the global frames;
- auto-disarm COM_DISARM_PRFLT (10 s) after arming without a take-off, and on landing;
- cruise at MPC_XY_CRUISE; DO_CHANGE_SPEED always ACCEPTED and kept across modes (``cruise.py``).
Home lies at PX4 SITL's default altitude (``GROUND_AMSL_M``: PX4_HOME_ALT 488 m).
"""
from __future__ import annotations

import math

from gcs.protocol.mission import DIALECT as M
from sitl_stub.autopilot import PX4_MODES, Autopilot

MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STAB = 1, 2, 3, 4, 5, 6, 7
SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 2, 3, 4, 5, 6


def px4_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


AUTO_TAKEOFF, AUTO_LOITER, AUTO_MISSION = px4_mode(4, 2), px4_mode(4, 3), px4_mode(4, 4)
AUTO_RTL, AUTO_LAND = px4_mode(4, 5), px4_mode(4, 6)
MANUAL_MAINS = frozenset({MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_ACRO, MAIN_STAB})  # need RC
KNOWN_MAINS = MANUAL_MAINS | {MAIN_AUTO, MAIN_OFFBOARD, 8, 9, 10}
MIS_TAKEOFF_ALT_M = 2.5  # mission_params.c / docs.px4.io "Takeoff Mode"
COM_DISARM_PRFLT_S = 10.0  # commander_params.yaml: auto-disarm if not taking off
REPOSITION_CHANGE_MODE = 1  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE


class Px4Autopilot(Autopilot):
    """PX4's Commander and Navigator, as far as a ground station sees them."""

    MAV_AUTOPILOT = M.MAV_AUTOPILOT_PX4
    AUTO, GUIDED, RTL, LAND = AUTO_MISSION, AUTO_LOITER, AUTO_RTL, AUTO_LAND
    MODES = PX4_MODES
    TAKEOFF_MODES = frozenset(PX4_MODES)  # NAV_TAKEOFF switches to AUTO.TAKEOFF from any mode
    FIRST = 0
    REFUSED = M.MAV_RESULT_TEMPORARILY_REJECTED
    GROUND_AMSL_M = 488.0  # PX4 SITL's PX4_HOME_ALT
    START_WITHOUT_MISSION = False  # "Mission start denied! No valid mission"
    CRUISE_PARAM = ("MPC_XY_CRUISE", 1.0)  # m/s; stock default 5 (multicopter_position_control params)
    CRUISE_PERSISTS = True  # the navigator keeps a commanded speed across modes

    def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
        super().__init__(*args, **kwargs)
        self.mode = AUTO_LOITER
        self.disarm_at: float | None = None
        self._takeoff_alt_m: float | None = None  # a take-off asked for before arming
        self._hold_until: float | None = None

    # the server ticks a vehicle while ``wait_until`` is set: a timed hold or the auto-disarm
    @property
    def wait_until(self) -> float | None:  # type: ignore[override]
        times = [t for t in (self._hold_until, self.disarm_at) if t is not None]
        return min(times, default=None)

    @wait_until.setter
    def wait_until(self, t: float | None) -> None:
        self._hold_until = t

    def can_run(self, mode: int) -> bool:
        """Whether PX4 would let ``mode`` run now (its mode requirements)."""
        main, sub = (mode >> 16) & 0xFF, (mode >> 24) & 0xFF
        if main in MANUAL_MAINS or main == MAIN_OFFBOARD:
            return False  # no RC, no offboard setpoints
        if mode == AUTO_MISSION:
            return bool(self.items)
        return main == MAIN_AUTO and sub in (SUB_TAKEOFF, SUB_LOITER, SUB_RTL, SUB_LAND)

    def command_mode(self, p2: float, p3: float) -> int:
        """DO_SET_MODE's params 2 (main) and 3 (sub) as a custom mode (AUTO sub 0: MISSION)."""
        main, sub = int(p2), int(p3) if math.isfinite(p3) else 0
        return AUTO_MISSION if main == MAIN_AUTO and sub == 0 else px4_mode(main, sub)

    def set_mode(self, mode: int, now: float) -> bool:
        main = (mode >> 16) & 0xFF
        if main not in KNOWN_MAINS:
            return True  # Commander: no matching nav state, ACCEPTED with no change
        if not self.can_run(mode):
            return False
        if mode == AUTO_TAKEOFF:
            return self.takeoff(math.nan)
        return super().set_mode(mode, now)

    def arm(self, now: float) -> bool:
        """Arming is checked against the current mode (``canArm(nav_state)``)."""
        if self.armed:
            return True
        if self.mode in (AUTO_RTL, AUTO_LAND) or not self.can_run(self.mode) or not super().arm(now):
            return False
        self.disarm_at = now + COM_DISARM_PRFLT_S
        if self.mode == AUTO_TAKEOFF and self._takeoff_alt_m is not None:
            self._climb(self._takeoff_alt_m)
        return True

    def disarm(self, force: bool) -> bool:
        ok = super().disarm(force)
        if ok:
            self.disarm_at = None
        return ok

    def takeoff(self, alt_m: float) -> bool:
        """NAV_TAKEOFF, ``alt_m`` AMSL (NaN: the current altitude + MIS_TAKEOFF_ALT)."""
        if self.world.jammed[self.i] or self.airborne and self.mode != AUTO_TAKEOFF:
            return False
        here = float(self.world.alt[self.i])
        rel = alt_m - self.GROUND_AMSL_M if math.isfinite(alt_m) else here + MIS_TAKEOFF_ALT_M
        self.mode, self.running, self._takeoff_alt_m = AUTO_TAKEOFF, False, max(rel, here)
        if self.armed:
            self._climb(self._takeoff_alt_m)
        return True

    def _climb(self, rel_alt_m: float) -> None:
        self.disarm_at = None  # taking off: no auto-disarm
        self.world.set_goal(self.i, *self.world.pos[self.i], rel_alt_m)

    def reposition_speed(self, speed_mps: float) -> None:
        """DO_REPOSITION's param 1, the ground speed: flown where positive and finite, else the cruising speed
        goes back to MPC_XY_CRUISE (navigator_main.cpp, ``VEHICLE_CMD_DO_REPOSITION``: ``cruising_speed``
        is param 1 if above zero, else the default; docs/sources/px4-behaviour.md, 5)."""
        self.cruise.command(0.0, speed_mps, True)

    def reposition_flags(self, flags: float) -> int | None:
        """Commander's DO_REPOSITION check: None if it may go on, else the MAV_RESULT."""
        bits = int(flags) if math.isfinite(flags) else 0
        return None if bits == REPOSITION_CHANGE_MODE else M.MAV_RESULT_UNSUPPORTED

    def relative_alt(self, alt_m: float, frame: int) -> float:
        """A command's altitude above home: AMSL in the global frames (navigator_main.cpp)."""
        if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT) and math.isfinite(alt_m):
            return alt_m - self.GROUND_AMSL_M
        return alt_m

    def start_mission(self, now: float, first: int | None) -> bool:
        """MISSION_START / AUTO.MISSION: needs a mission; MISSION_START also arms (Commander)."""
        if not self.items or (not self.armed and not self.arm_for_mission(now)):
            return False
        return super().start_mission(now, first)

    def arm_for_mission(self, now: float) -> bool:
        was, self.mode = self.mode, AUTO_MISSION
        if not self.arm(now):
            self.mode = was
            return False
        return True

    def on_arrived(self, now: float) -> None:
        if self.mode == AUTO_TAKEOFF:  # take-off complete: hold there (Commander -> AUTO.LOITER)
            self.mode, self._takeoff_alt_m = AUTO_LOITER, None
            self.text("Takeoff completed")
            return
        super().on_arrived(now)

    def tick(self, now: float) -> None:
        if self.disarm_at is not None and now >= self.disarm_at:
            self.disarm_at = None
            if not self.airborne and self.disarm(force=False):
                self.text("Disarmed by auto preflight disarming")
        if self._hold_until is not None:
            super().tick(now)

    def on_landed(self, now: float) -> None:
        """Touchdown: PX4 disarms after landing (COM_DISARM_LAND) whatever the mode."""
        if self.armed:
            self.disarm(force=False)
