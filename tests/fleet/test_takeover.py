"""Takeover (gcs.fleet.takeover) with its real parts, sans-IO: a swarm, take-off sequences, the
uploader and the controller, and per vehicle a vehicle side that answers (a
``MissionServer`` for downloads, every command ACKed). Restarts counted once, a restart
during a download, a GCS restarted during a hold, missions read back that end short of
their slot or are not ours, a target moved by an operator, a failsafe landing."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs.control.controller import ControlParams, Controller, VehicleView
from gcs.fleet.autopilot import ARDUCOPTER
from gcs.fleet.modes import ModeKeeper
from gcs.fleet.takeoff import Flight
from gcs.protocol.mission import MissionItem, waypoint
from gcs.protocol.mission_server import MissionServer
from gcs.fleet.takeover import Takeover
from gcs.control.safety import Geofence
from gcs.fleet.swarm import Swarm
from gcs.fleet.uploader import Uploader
from models.world import formation
from models.world.geo import Home
from tests.fleet.helpers import M, Radio, heartbeat, position

HOME = Home(36.3725, 127.3604, 30.0)
AUTO, GUIDED, LOITER = ARDUCOPTER.auto, ARDUCOPTER.guided, ARDUCOPTER.loiter


def mission(path: list[tuple[float, float]]) -> tuple[MissionItem, ...]:
    """As the service uploads one: item 0 = home, then the waypoints at 30 m."""
    return tuple([waypoint(0, HOME.lat, HOME.lon, 0.0)]
                 + [waypoint(i, *HOME.to_global(x, y), 30.0) for i, (x, y) in enumerate(path, start=1)])


class Bench:
    """The service's restart glue without sockets: ``hear`` feeds one vehicle message as
    ``Service._ingest`` does and lets the vehicle side answer what goes out."""

    def __init__(self, target: tuple[float, float] = (300.0, 0.0), n: int = 1, **params: Any) -> None:
        self.modes = ModeKeeper()
        self.swarm, self.fl, self.up = Swarm(HOME), Flight(30.0, modes=self.modes), Uploader(modes=self.modes)
        self.ctl = Controller(ControlParams(target=target, **params), None, held=self.modes.is_held)
        self.logs: list[str] = []
        self.tk = Takeover(HOME, self.swarm, self.fl, self.up, self.ctl, self.logs.append, modes=self.modes)
        self.radios = {s: Radio(s) for s in range(1, n + 1)}
        self.servers = {s: MissionServer(s, 1) for s in range(1, n + 1)}
        self.gcs = Radio(255, 190)
        self.deaf: set[int] = set()  # vehicles whose answers are held back
        self.held_back: list[tuple[int, Any]] = []
        self.commands: list[tuple[int, int]] = []  # (sysid, MAV_CMD) of every command sent
        self.started = False

    def hear(self, s: int, msg: Any, now: float) -> None:
        m = self.radios[s].frame(msg)
        new = s not in self.swarm.vehicles
        v = self.swarm.handle(m, "a", now)
        assert v is not None
        out = self.fl.add(s, now) if new else []
        out += self.fl.handle_message(s, m, now) + self.up.handle_message(s, m, now)
        out += self.tk.on_message(v, m, now, self.started)
        if m.get_type() == "GLOBAL_POSITION_INT":
            self.fl.update(s, v.airborne_alt_m, v.armed)
        self.answer(out, now)

    def answer(self, out: list[tuple[int, Any]], now: float) -> None:
        for s, msg in out:
            if s in self.deaf:
                self.held_back.append((s, msg))
                continue
            kind = msg.get_type()
            if kind in ("COMMAND_LONG", "COMMAND_INT"):
                self.commands.append((s, int(msg.command)))
                replies = [M.MAVLink_command_ack_message(msg.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)]
            elif kind.startswith("MISSION"):
                replies = self.servers[s].handle_message(self.gcs.frame(msg), now)
            else:
                replies = []
            for r in replies:
                self.hear(s, r, now)

    def release(self, s: int, now: float) -> None:
        """Vehicle ``s`` answers again, what was held back first."""
        self.deaf.discard(s)
        back, self.held_back = [o for o in self.held_back if o[0] == s], [o for o in self.held_back if o[0] != s]
        self.answer(back, now)

    def flying(self, s: int, xy: tuple[float, float], now: float, boot_s: float, mode: int = AUTO) -> None:
        self.hear(s, heartbeat(mode, armed=True), now)
        self.hear(s, position(boot_s, *HOME.to_global(*xy), 30.0), now + 0.01)

    def takeover(self, now: float) -> bool:
        """What the service's first tick does once the downloads are in."""
        assert not self.tk.downloads.pending
        ok = self.tk.adopt(1.0, now)
        self.started = True
        self.commands.clear()  # the found vehicles' telemetry rates: commands from here on count
        return ok


def slots(n: int, target: tuple[float, float], heading: float) -> np.ndarray:
    return np.array(target) + formation.slots(n, "triangle", 10.0, heading)


def test_one_reboot_is_one_restart_even_with_a_heartbeat_between_its_frames() -> None:
    b = Bench()
    b.servers[1].items = mission([(100.0, 0.0), (300.0, 0.0)])
    b.flying(1, (40.0, 0.0), 0.0, 50.0)
    assert b.takeover(0.5) and sorted(b.tk.recovered) == [1] and math.dist(b.ctl.goals[1], (300.0, 0.0)) < 0.05
    # the autopilot reboots: on the ground, disarmed, its boot clock near 0
    b.hear(1, heartbeat(0, armed=False), 5.0)
    b.hear(1, position(0.4, HOME.lat, HOME.lon, 0.0), 5.1)
    assert b.tk.restarts == {} and not b.commands, "one frame behind is no restart yet"
    b.hear(1, heartbeat(0, armed=False), 5.15)  # a heartbeat between the two back-clock frames
    b.hear(1, position(0.6, HOME.lat, HOME.lon, 0.0), 5.2)
    assert b.tk.restarts == {1: 1} and 1 not in b.up.missions
    b.hear(1, heartbeat(0, armed=False), 5.3)
    b.hear(1, position(0.8, HOME.lat, HOME.lon, 0.0), 5.4)
    assert b.tk.restarts == {1: 1}, b.logs
    arms = [c for s, c in b.commands if c == M.MAV_CMD_COMPONENT_ARM_DISARM]
    assert len(arms) == 1 and b.fl.phase(1) == "climbing", (b.commands, b.fl.phase(1))
    assert b.tk.due(True) and b.tk.between_ticks(2.0, True) == []  # not airborne yet: nothing to upload
    b.hear(1, heartbeat(GUIDED, armed=True), 9.0)
    b.hear(1, position(4.0, HOME.lat, HOME.lon, 30.0), 9.1)
    got = b.tk.between_ticks(3.0, True)
    assert [(s, v) for s, _, v in got] == [(1, 2)] and math.dist(got[0][1][-1], (300.0, 0.0)) < 1e-6
    assert not b.tk.due(True)


def test_a_vehicle_restarted_while_another_downloads_is_not_given_its_old_mission() -> None:
    b = Bench(n=2)
    s1 = slots(2, (300.0, 0.0), 0.0)
    for s in (1, 2):
        b.servers[s].items = mission([(150.0, 0.0), tuple(s1[s - 1])])
    b.deaf.add(1)  # vehicle 1's download stays in flight
    for s in (1, 2):
        b.flying(s, (40.0, 10.0 * s), 0.0, 50.0)
    assert 2 in b.tk.downloads.results and b.tk.downloads.pending
    b.hear(2, heartbeat(0, armed=False), 5.0)  # vehicle 2 reboots meanwhile
    b.hear(2, position(0.4, HOME.lat, HOME.lon, 0.0), 5.1)
    b.hear(2, position(0.6, HOME.lat, HOME.lon, 0.0), 5.2)
    assert b.tk.restarts == {2: 1}
    b.tk.between_ticks(0.5, False)
    b.release(1, 6.0)
    assert b.takeover(6.5) and sorted(b.tk.recovered) == [1], b.logs
    assert b.up.active_version(2) == 0 and 2 not in b.ctl.goals
    b.hear(2, heartbeat(GUIDED, armed=True), 9.0)
    b.hear(2, position(4.0, HOME.lat, HOME.lon, 30.0), 9.1)
    got = b.tk.between_ticks(3.0, True)  # airborne again: a free slot and a fresh path to it
    assert [s for s, _, _ in got] == [2] and math.dist(got[0][1][-1], tuple(s1[1])) < 0.5, (got, s1)


def test_a_gcs_restarted_during_a_hold_keeps_the_swarm_held() -> None:
    b = Bench(n=2)
    s1 = slots(2, (300.0, 0.0), 0.0)
    for s in (1, 2):
        b.servers[s].items = mission([(150.0, 0.0), tuple(s1[s - 1])])
        b.flying(s, (100.0, 10.0 * s), 0.0, 50.0, mode=LOITER)
    assert sorted(b.tk.downloads.results) == [1, 2], "missions of vehicles found in LOITER are read back"
    assert b.takeover(1.0) and sorted(b.tk.recovered) == [1, 2]
    assert b.ctl.held and b.modes.held and any("found in LOITER" in s for s in b.logs), b.logs
    assert not b.tk.may_resume(1, 100.0), "no AUTO while held"
    views = [VehicleView(s, 100.0, 10.0 * s, True, 2, False, 1) for s in (1, 2)]
    assert b.ctl.tick(10.0, None, views, start=False).uploads == []
    assert not any(c == M.MAV_CMD_DO_SET_MODE for _, c in b.commands)
    b.modes.release()  # an operator's resume
    assert b.tk.may_resume(1, 100.0)


def test_read_back_ends_are_snapped_to_slots_and_missions_not_ours_refused() -> None:
    b = Bench(n=5, geofence=Geofence(-50.0, 400.0, -200.0, 200.0))
    s3 = slots(5, (300.0, 0.0), 0.0)
    cut = (s3[2][0] - 5.0, s3[2][1] - 45.0)  # vehicle 3's path was cut short 45 m of its slot by a zone
    paths = {1: [tuple(s3[0])], 2: [tuple(s3[1])], 3: [(150.0, -30.0), cut],
             4: [(150.0, 0.0), (800.0, 0.0)],  # leaves the geofence; and far from any slot
             5: [(150.0, 0.0), (300.0, 0.0)]}
    for s, p in paths.items():
        b.servers[s].items = mission(p)
    zero = list(b.servers[5].items)
    zero[1] = waypoint(1, 0.0, 0.0, 30.0)  # an unset position: no mission of ours
    b.servers[5].items = tuple(zero)
    for s in paths:
        b.flying(s, (60.0, 5.0 * s), 0.0, 50.0)
    assert b.takeover(1.0)
    assert sorted(b.tk.recovered) == [1, 2, 3], b.logs
    # its goal is the free slot nearest the end it was cut short at, not the cut
    d = [math.dist(b.ctl.goals[3], tuple(p)) for p in s3]
    j = int(np.argmin(d))
    assert d[j] < 0.5 and j not in (0, 1), (b.ctl.goals[3], s3)
    assert j == min((2, 3, 4), key=lambda k: math.dist(cut, tuple(s3[k])))
    assert np.allclose(b.ctl.paths[3][-1], cut, atol=0.05), "the path read back is kept"
    assert any("vehicle 4" in s and "scratch" in s for s in b.logs) and any("vehicle 5" in s for s in b.logs)
    # the slot comes free: vehicle 3 is re-planned to it, not declared arrived at the cut
    v3 = VehicleView(3, *cut, True, 2, False, 1)
    assert b.ctl._goal_freed(v3)
    b.ctl._note_arrivals([v3])
    assert 3 not in b.ctl.arrived


def test_a_target_moved_by_an_operator_is_read_back_from_the_missions() -> None:
    b = Bench(target=(300.0, 0.0), n=4)
    moved = (120.0, 150.0)
    s4 = slots(4, moved, 1.1)
    for s in (1, 2, 3):
        b.servers[s].items = mission([(80.0, 60.0), tuple(s4[s - 1])])
    for s in (1, 2, 3, 4):
        b.flying(s, (50.0, 5.0 * s), 0.0, 50.0)
    b.servers[4].items = ()  # lost its mission: planned from scratch, a free slot
    assert b.takeover(1.0) and sorted(b.tk.recovered) == [1, 2, 3]
    assert math.dist(b.ctl.params.target, moved) < 0.5, (b.ctl.params.target, b.logs)
    got = b.tk.between_ticks(2.0, True)
    assert [s for s, _, _ in got] == [4] and math.dist(got[0][1][-1], tuple(s4[3])) < 0.5, (got, s4)


def test_a_vehicle_landed_without_a_restart_is_alerted_not_taken_off() -> None:
    b = Bench()
    b.servers[1].items = mission([(100.0, 0.0), (300.0, 0.0)])
    b.flying(1, (40.0, 0.0), 0.0, 50.0)
    assert b.takeover(0.5)
    for i in range(3):  # a failsafe landed it: disarmed on the ground, its clock going on
        b.hear(1, heartbeat(9, armed=False), 5.0 + i)
        b.hear(1, position(60.0 + i, *HOME.to_global(80.0, 0.0), 0.0), 5.1 + i)
    v = b.swarm.vehicles[1]
    assert b.tk.restarts == {} and not b.commands, b.commands
    assert len([a for a in v.alerts if "on the ground" in a]) == 1, v.alerts
    assert not b.fl.ready(1) and b.tk.between_ticks(3.0, True) == []


def test_missions_are_adopted_once_even_when_none_is_usable() -> None:
    b = Bench(n=2)
    b.servers[1].items = ()
    b.deaf.add(2)
    for s in (1, 2):
        b.flying(s, (40.0, 10.0 * s), 0.0, 50.0)
    t = 1.0
    while b.tk.downloads.pending and t < 300.0:  # vehicle 2 never answers
        t = b.tk.downloads.next_timer() or t + 1.0
        b.tk.downloads.handle_timer(t)
    assert not b.tk.adopt(1.0, t) and len([s for s in b.logs if "scratch" in s]) == 2
    assert not b.tk.downloads.results, "tried once: the service does not adopt again"
    assert not b.tk.adopt(2.0, t) and len([s for s in b.logs if "scratch" in s]) == 2


def test_a_restarted_vehicle_walled_in_by_zones_holds_instead_of_flying_through_them() -> None:
    """Issue 13, item 11: the fresh path after a restart skipped the safety check; with the
    slot walled in, ``fresh_path`` gave a straight leg through two zones and it was sent."""
    from gcs.control.planner import Zone
    b = Bench()
    b.servers[1].items = mission([(100.0, 0.0), (300.0, 0.0)])
    b.flying(1, (40.0, 0.0), 0.0, 50.0)
    assert b.takeover(0.5)
    b.hear(1, heartbeat(0, armed=False), 5.0)  # it reboots, takes off again
    b.hear(1, position(0.4, HOME.lat, HOME.lon, 0.0), 5.1)
    b.hear(1, position(0.6, HOME.lat, HOME.lon, 0.0), 5.2)
    b.hear(1, heartbeat(GUIDED, armed=True), 9.0)
    b.hear(1, position(4.0, HOME.lat, HOME.lon, 30.0), 9.1)
    b.ctl.zones = [Zone(150.0, 0.0, 30.0)] + [Zone(300 + 60 * math.cos(a), 60 * math.sin(a), 35.0)
                                              for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
    b.commands.clear()
    assert b.tk.between_ticks(3.0, True) == []  # nothing unsafe is handed out to upload
    out = b.tk.holds_out(9.2)
    b.answer(out, 9.2)
    loiter = [msg for _, msg in out if msg.get_type() == "COMMAND_LONG" and int(msg.command) == M.MAV_CMD_DO_SET_MODE]
    assert loiter and int(loiter[0].param2) == LOITER, out
    alerts = b.swarm.vehicles[1].alerts
    assert any("not sent" in a and "inside danger zone" in a and "LOITER" in a for a in alerts), alerts
    assert 1 in b.ctl.unsent and b.tk.holds_out(9.3) == []


def test_every_upload_goes_through_the_station_whose_plans_are_checked() -> None:
    """The one call site of ``Uploader.upload`` is ``Station.start_upload``, fed by the
    controller (``check_plan`` in ``Controller._request``) and by ``Takeover.between_ticks``
    (``check_plan`` before a fresh path is handed out): a new call site fails this test."""
    import re
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    sites = {str(p.relative_to(root)) for p in (root / "gcs").rglob("*.py")
             if re.search(r"uploader\.upload\(", p.read_text(encoding="utf-8"))}
    assert sites == {"gcs/fleet/station.py"}, sites
    station = (root / "gcs/fleet/station.py").read_text(encoding="utf-8")
    assert len(re.findall(r"uploader\.upload\(", station)) == 1
    callers = re.findall(r"self\.start_upload\(", station)
    assert len(callers) == 2, callers  # the tick's (controller) requests and between_ticks' fresh paths
    takeover = (root / "gcs/fleet/takeover.py").read_text(encoding="utf-8")
    assert "safety.check_plan(" in takeover
