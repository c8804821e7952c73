"""One vehicle's flight logic, as ArduCopter shows it to a ground station.

Modes, arming, takeoff and landing, and flying the accepted mission in AUTO (ArduPilot
conventions: item 0 is home, flight starts at item 1, NAV_WAYPOINT's param2 is the
acceptance radius, after the last item the vehicle holds there). Motion itself is the
world's (``world.py``): the autopilot only sets goals and reacts to arrivals and
touchdowns; how fast it flies is ``cruise.py``'s (WPNAV_SPEED, DO_CHANGE_SPEED). Messages it wants sent (MISSION_CURRENT on change, MISSION_ITEM_REACHED,
STATUSTEXT) go to ``outbox``; the vehicle drains it. Times are simulated seconds.
"""
from __future__ import annotations

import math
from typing import Any

from gcs.protocol.mission import DIALECT as M
from gcs.protocol.mission import MissionItem
from models.world.geo import Home
from sitl_stub.cruise import Cruise
from sitl_stub.world import World

# ArduCopter custom modes (ArduCopter/mode.h)
STABILIZE, ALT_HOLD, AUTO, GUIDED, LOITER, RTL, LAND, POSHOLD, BRAKE = 0, 2, 3, 4, 5, 6, 9, 16, 17
COPTER_MODES = {STABILIZE: "STABILIZE", ALT_HOLD: "ALT_HOLD", AUTO: "AUTO", GUIDED: "GUIDED", LOITER: "LOITER",
                RTL: "RTL", LAND: "LAND", POSHOLD: "POSHOLD", BRAKE: "BRAKE"}
# PX4's custom modes, main << 16 | sub << 24 (px4_custom_mode.h): none is an ArduCopter number
PX4_MODES = {3 << 16: "POSCTL", 1 << 16: "MANUAL", 2 << 16: "ALTCTL", 6 << 16: "OFFBOARD",
             4 << 16 | 2 << 24: "AUTO.TAKEOFF", 4 << 16 | 3 << 24: "AUTO.LOITER", 4 << 16 | 4 << 24: "AUTO.MISSION",
             4 << 16 | 5 << 24: "AUTO.RTL", 4 << 16 | 6 << 24: "AUTO.LAND"}
MODE_NAMES = {**COPTER_MODES, **PX4_MODES}  # what the truth file and the progress lines name
HOLDING_MODES = frozenset({STABILIZE, ALT_HOLD, GUIDED, LOITER, POSHOLD, BRAKE})
TAKEOFF_MODES = frozenset({GUIDED, LOITER, POSHOLD, ALT_HOLD})
WP_RADIUS_M = 2.0  # ArduCopter WPNAV_RADIUS default (2 m)
# MAV_CMD_NAV_* items that move the vehicle; everything else in a mission is skipped
NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME = 16, 17, 19
NAV_RTL, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 20, 21, 22, 178


class Autopilot:
    """Mode, arming and mission execution of vehicle ``index`` in ``world`` (ArduCopter's;
    ``sitl_stub.px4.Px4Autopilot`` is PX4's, with its own mode numbers and rules)."""

    MAV_AUTOPILOT = M.MAV_AUTOPILOT_ARDUPILOTMEGA  # HEARTBEAT.autopilot
    AUTO, GUIDED, RTL, LAND = AUTO, GUIDED, RTL, LAND
    MODES = COPTER_MODES
    TAKEOFF_MODES = TAKEOFF_MODES
    FIRST = 1  # the first mission item flown (item 0 is home)
    REFUSED = M.MAV_RESULT_FAILED  # what ArduPilot answers a command it cannot run
    GROUND_AMSL_M = 0.0  # home's altitude above sea level (m)
    START_WITHOUT_MISSION = True  # MISSION_START with none: ArduCopter holds (PX4 denies)
    CRUISE_PARAM = ("WPNAV_SPEED", 100.0)  # the cruise parameter and its units per m/s (cm/s)
    CRUISE_PERSISTS = False  # a DO_CHANGE_SPEED lasts until the next mode change (cruise.py)

    def __init__(self, world: World, index: int, home: Home, flight_alt_m: float) -> None:
        self.world = world
        self.i = index
        self.home = home
        self.launch = (float(world.pos[index, 0]), float(world.pos[index, 1]))
        self.flight_alt_m = flight_alt_m
        self.mode = STABILIZE
        self.armed = False
        self.items: tuple[MissionItem, ...] = ()
        self.seq = 0
        self.running = False  # AUTO is executing the mission (not waiting on the ground)
        self.mission_done = False
        self.wait_until: float | None = None  # a timed hold at the current item ends then
        self.outbox: list[Any] = []
        # the scenario's swarm.speed_mps (world.speed at boot) is the cruise parameter's value
        self.cruise = Cruise(world, index, *self.CRUISE_PARAM, self.CRUISE_PERSISTS)

    # --- state seen by telemetry -------------------------------------------------------
    @property
    def airborne(self) -> bool:
        """Off the ground."""
        return bool(self.world.alt[self.i] > 0.05)

    def landed_state(self) -> int:
        """MAV_LANDED_STATE."""
        w, i = self.world, self.i
        if not self.airborne:
            return M.MAV_LANDED_STATE_TAKEOFF if self.armed and w.goal_alt[i] > 0 else M.MAV_LANDED_STATE_ON_GROUND
        if w.goal_alt[i] <= 0:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def mission_state(self) -> int:
        """MISSION_STATE for MISSION_CURRENT."""
        if not self.items:
            return M.MISSION_STATE_NO_MISSION
        if self.mission_done:
            return M.MISSION_STATE_COMPLETE
        if self.mode == self.AUTO and self.running:
            return M.MISSION_STATE_ACTIVE
        return M.MISSION_STATE_NOT_STARTED if self.seq <= self.FIRST else M.MISSION_STATE_PAUSED

    # --- arming and modes --------------------------------------------------------------
    def arm(self, now: float) -> bool:
        """Arm (ArduCopter refuses in RTL and LAND); True if armed afterwards."""
        if self.world.jammed[self.i] or self.mode in (self.RTL, self.LAND):
            return False
        self.armed = True
        self.world.powered[self.i] = True
        self.world.set_goal(self.i, *self.world.pos[self.i], 0.0)
        self.text("Arming motors")
        return True

    def disarm(self, force: bool) -> bool:
        """Disarm: on the ground, or anywhere when forced (the vehicle then drops)."""
        if self.airborne and not force:
            return False
        self.armed = False
        self.running = False
        self.world.powered[self.i] = False
        self.world.alt[self.i] = 0.0
        self.world.vel[self.i] = 0.0
        self.text("Disarming motors")
        return True

    def set_mode(self, mode: int, now: float) -> bool:
        """Enter ArduCopter custom mode ``mode``; False (unchanged) for an unknown one."""
        if mode not in self.MODES:
            return False
        old, self.mode = self.mode, mode
        self._mode_entered(old)
        self.running = False
        self.wait_until = None
        if mode == self.AUTO:
            if self.armed and self.airborne:
                self.start_mission(now, None)
            elif self.airborne:
                self.world.hold(self.i)
        elif mode == self.RTL:
            self._rtl()
        elif mode == self.LAND:
            self._land_here()
        elif self.armed:
            self.world.hold(self.i)
        return True

    def command_mode(self, p2: float, p3: float) -> int:
        """The custom mode DO_SET_MODE asks for: ArduPilot's is param 2."""
        return int(p2)

    def reposition_flags(self, flags: float) -> int | None:
        """DO_REPOSITION's param 2: ArduCopter flies to the point in GUIDED whatever it says."""
        return None

    def reposition_speed(self, speed_mps: float) -> None:
        """DO_REPOSITION's param 1, the ground speed: ArduCopter ignores it (GCS_MAVLink_Copter.cpp
        ``handle_command_int_do_reposition`` reads the location and the change-mode flag only)."""

    def relative_alt(self, alt_m: float, frame: int) -> float:
        """A command's altitude above home (the stub's ArduCopter reads every frame so)."""
        return alt_m

    def takeoff(self, alt_m: float) -> bool:
        """MAV_CMD_NAV_TAKEOFF: climb straight up to ``alt_m`` (0: the scenario's flight altitude)."""
        if not self.armed or self.mode not in self.TAKEOFF_MODES or self.airborne or self.world.jammed[self.i]:
            return False
        alt = alt_m if alt_m > 0 and math.isfinite(alt_m) else self.flight_alt_m
        self.world.set_goal(self.i, *self.world.pos[self.i], alt)
        return True

    def change_speed(self, speed_type: float, speed_mps: float) -> int:
        """MAV_CMD_DO_CHANGE_SPEED (param 1 speed type, param 2 m/s): the MAV_RESULT (``cruise.py``)."""
        return self.cruise.command(speed_type, speed_mps, self.mode in (self.AUTO, self.GUIDED, self.RTL))

    def _mode_entered(self, old: int) -> None:
        if self.mode != old and self.mode in (self.AUTO, self.GUIDED, self.RTL):
            self.cruise.mode_entered()

    def reposition(self, lat: float, lon: float, alt_m: float, now: float) -> bool:
        """Fly to a point in GUIDED (DO_REPOSITION / SET_POSITION_TARGET_GLOBAL_INT)."""
        if not self.armed or not self.airborne or not (math.isfinite(lat) and math.isfinite(lon)):
            return False
        if self.mode != self.GUIDED:
            self.set_mode(self.GUIDED, now)
        x, y = self.home.to_local(lat, lon)
        alt = alt_m if math.isfinite(alt_m) and alt_m > 0 else float(self.world.alt[self.i])
        self.world.set_goal(self.i, x, y, alt)
        return True

    # --- the mission -------------------------------------------------------------------
    def load_mission(self, items: tuple[MissionItem, ...], now: float) -> None:
        """A new mission was accepted; in AUTO in flight it is flown from item 1 at once."""
        self.items = items
        self.mission_done = False
        self.seq = self.FIRST if len(items) > self.FIRST else 0
        if self.mode == self.AUTO and self.running:
            self._start_item(self.seq, now)
        self._announce_current()

    def clear_mission(self) -> None:
        """The mission was cleared: hold position."""
        self.items, self.seq, self.running, self.mission_done = (), 0, False, False
        if self.mode == self.AUTO and self.airborne:
            self.world.hold(self.i)
        self._announce_current()

    def set_current(self, seq: int, now: float) -> bool:
        """Jump to item ``seq`` (MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT)."""
        if not 0 <= seq < len(self.items):
            return False
        self.mission_done = False
        if self.mode == self.AUTO and self.running:
            self._start_item(max(seq, self.FIRST), now)
        else:
            self.seq = seq
        self._announce_current()
        return True

    def start_mission(self, now: float, first: int | None) -> bool:
        """MAV_CMD_MISSION_START (or AUTO in flight): fly from ``first`` or the current item."""
        if not self.armed or self.world.jammed[self.i]:
            return False
        old, self.mode = self.mode, self.AUTO
        self._mode_entered(old)
        self.running = True
        self.mission_done = False
        if not self.items:
            self.world.hold(self.i)
            return True
        start = first if first is not None and self.FIRST <= first < len(self.items) else max(self.seq, self.FIRST)
        self._start_item(start, now)
        self._announce_current()
        return True

    def _start_item(self, seq: int, now: float) -> None:
        """Begin item ``seq``; DO items take effect and are passed at once."""
        self.wait_until = None
        while seq < len(self.items):
            self.seq = seq
            if self._begin(self.items[seq]):
                self._announce_current()
                return
            seq += 1
        self._finish()

    def _begin(self, it: MissionItem) -> bool:
        """Start one item; True if it is a NAV item the vehicle now flies."""
        w, i = self.world, self.i
        alt = it.z if it.z > 0 else max(float(w.alt[i]), self.flight_alt_m)
        if it.command == NAV_TAKEOFF:
            w.set_goal(i, *w.pos[i], max(it.z, 1.0), radius_m=WP_RADIUS_M)
        elif it.command in (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME):
            x, y = self._item_xy(it)
            radius = it.param2 if it.command == NAV_WAYPOINT and it.param2 > 0 else WP_RADIUS_M
            w.set_goal(i, x, y, alt, radius_m=radius)
        elif it.command == NAV_RTL:
            self._rtl()
        elif it.command == NAV_LAND:
            x, y = self._item_xy(it) if (it.x or it.y) else (float(w.pos[i, 0]), float(w.pos[i, 1]))
            w.set_goal(i, x, y, float(w.alt[i]), radius_m=WP_RADIUS_M)
        else:
            if it.command == DO_CHANGE_SPEED:
                self.cruise.mission_item(it.param1, it.param2)
            return False
        return True

    def _item_xy(self, it: MissionItem) -> tuple[float, float]:
        if it.x == 0 and it.y == 0:
            return float(self.world.pos[self.i, 0]), float(self.world.pos[self.i, 1])
        return self.home.to_local(it.lat, it.lon)

    def _finish(self) -> None:
        """After the last item: hold at the last waypoint (ArduCopter without a final RTL)."""
        self.mission_done = True
        self.seq = max(len(self.items) - 1, 0)
        self.world.hold(self.i)
        self._announce_current()
        self.text("Mission complete")

    # --- events from the world ---------------------------------------------------------
    def on_arrived(self, now: float) -> None:
        """The world says the goal was reached."""
        if self.mode in (self.RTL,) or (self.mode == self.AUTO and self._current_cmd() == NAV_RTL):
            self._land_here()
            return
        if not (self.mode == self.AUTO and self.running and self.seq < len(self.items)):
            return
        it = self.items[self.seq]
        if it.command == NAV_LAND:
            self._land_here()
            return
        self.outbox.append(M.MAVLink_mission_item_reached_message(self.seq))
        self.text(f"Reached command #{self.seq}")
        if it.command == NAV_LOITER_UNLIM:
            return
        hold_s = it.param1 if it.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
        if hold_s > 0:
            self.wait_until = now + hold_s
        else:
            self._start_item(self.seq + 1, now)

    def tick(self, now: float) -> None:
        """Timed holds at waypoints (the caller calls this when ``wait_until`` has passed)."""
        if self.wait_until is not None and now >= self.wait_until:
            self.wait_until = None
            if self.mode == self.AUTO and self.running:
                self._start_item(self.seq + 1, now)

    def on_landed(self, now: float) -> None:
        """Touchdown: ArduCopter disarms after landing in LAND, RTL or a mission's NAV_LAND."""
        if self.mode in (self.LAND, self.RTL) or self.mode == self.AUTO:
            if self.mode == self.AUTO and self.running and self._current_cmd() in (NAV_LAND, NAV_RTL):
                self.outbox.append(M.MAVLink_mission_item_reached_message(self.seq))
                self.mission_done = True
            self.disarm(force=False)

    # --- helpers -----------------------------------------------------------------------
    def _current_cmd(self) -> int | None:
        return self.items[self.seq].command if 0 <= self.seq < len(self.items) else None

    def _rtl(self) -> None:
        if self.airborne:
            alt = max(float(self.world.alt[self.i]), 15.0)  # ArduCopter RTL_ALT default 15 m
            self.world.set_goal(self.i, *self.launch, alt, radius_m=WP_RADIUS_M)

    def _land_here(self) -> None:
        if self.airborne:
            self.world.set_goal(self.i, *self.world.pos[self.i], 0.0)
            self.world.awaiting[self.i] = False

    def _announce_current(self) -> None:
        self.outbox.append(self.mission_current_msg())

    def mission_current_msg(self) -> Any:
        """MISSION_CURRENT for the item being flown."""
        return M.MAVLink_mission_current_message(self.seq, len(self.items), self.mission_state(), 0)

    def text(self, s: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT as ArduPilot sends for events."""
        self.outbox.append(M.MAVLink_statustext_message(severity, s.encode()[:50]))
