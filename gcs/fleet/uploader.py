"""Mission uploads per vehicle, sans-IO, on the shared ``MissionUpload`` machine.

Each vehicle has one queue of jobs run one after another; vehicles' queues run
concurrently. A mission is a job chain: upload (timeouts from the vehicle's measured
RTT and loss), then either mode AUTO + MAV_CMD_MISSION_START (first mission) or
MISSION_SET_CURRENT to item 1 (a mission replaced in flight). Each mission is a
``gcs.fleet.plan.MissionPlan`` (its items and reposition targets derive from it); the
AUTO steps are the mode keeper's commands (``gcs.fleet.modes``: it makes them and owns
their tries, and its hold flag is the one ``held`` reads). What happened is reported as
``gcs.fleet.events`` through ``poll_events``; the per-vehicle state and the chain's steps
are in ``gcs.fleet.mission_state``. Every reply is fed to the
job of the vehicle it came from (by its source sysid), and each job matches it further
to its own transfer (MissionUpload checks sender, addressee and mission type; the
command sender checks sysid, compid and command), so one vehicle's ACK never satisfies
another's wait. A failed upload is retried by the loop after a back-off while it is
still the mission wanted; a newer mission supersedes an older one at once (a new
MISSION_COUNT restarts the vehicle's side).

Urgent missions (the one being flown runs into a danger zone) start with one
MAV_CMD_DO_REPOSITION (GUIDED) to the new path's first waypoint: a single command with
retries sized from the link, where an upload near a jammer costs the vehicle's 1 s
re-request per lost frame. While the upload runs, ``step_guided`` sends the vehicle on
waypoint by waypoint (one side command at a time, dropped before the AUTO so none can
arrive after it); once the mission is on board it is made current from the waypoint
reached and the vehicle resumes in AUTO.

Job objects follow the protocol package's shape: ``start(now)``, ``handle_message(msg,
now)``, ``handle_timer(now)`` return messages; ``next_timer()``; ``poll_events()``.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any

from gcs.fleet.events import (
    MissionStarted,
    MissionUploaded,
    ModeNotSet,
    RepositionFailed,
    Repositioned,
    UploadAttemptFailed,
    UploadGaveUp,
)
from gcs.fleet.machine import Out, fire_due
from gcs.fleet.mission_state import (  # COMMAND_TRIES, upload_backoff_s: read from here too
    COMMAND_RETRY_S,
    COMMAND_TRIES,
    Job,
    MissionState,
    fresh,
    succeeded,
    upload_backoff_s,
)
from gcs.fleet.modes import MISSION_RETRY, ModeKeeper
from gcs.fleet.one_command import LinkQuality, OneCommand, command_timeouts, transfer_timeouts
from gcs.fleet.plan import MissionPlan
from gcs.protocol.mission import MissionItem, MissionSetCurrent, MissionUpload, UploadCompleted, UploadFailed
from gcs.protocol.mission_types import DIALECT


class Uploader:
    """Runs mission uploads for many vehicles at once. Counters: see ``counters``."""

    def __init__(self, own_system: int = 255, own_component: int = 190,
                 link_quality: LinkQuality | None = None,
                 modes: ModeKeeper | None = None, ground_amsl: Callable[[int], float] | None = None,
                 speed_of: Callable[[int], float | None] | None = None) -> None:
        self.own = (own_system, own_component)
        # the ground speed a vehicle is told (m/s; None: its own default): DO_REPOSITION's param1
        self.speed_of = speed_of or (lambda sysid: None)
        # home's AMSL altitude under a vehicle (m): PX4 is told reposition altitudes AMSL
        self.ground_amsl = ground_amsl or (lambda sysid: 0.0)
        self.link_quality = link_quality or (lambda sysid: (0.1, 0.0))
        # the hold flag and the AUTO commands are the mode keeper's
        self.modes = modes or ModeKeeper(own_system=own_system, own_component=own_component,
                                         link_quality=self.link_quality)
        self.missions: dict[int, MissionState] = {}
        self.queues: dict[int, deque[Job]] = {}
        self.running: dict[int, Job] = {}
        self.comp: dict[int, int] = {}
        self.done = 0
        self.retries = 0
        self.failures = 0
        self.repositions = 0
        self.resumes = 0
        self.side: dict[int, OneCommand] = {}  # a reposition sent beside a running upload
        self._events: list[Any] = []  # gcs.fleet.events, for ``poll_events``

    @property
    def held(self) -> bool:
        """Operator hold (the mode keeper's flag): no AUTO, repositions or MISSION_START (``on_hold``)."""
        return self.modes.held

    def poll_events(self) -> list[Any]:
        """What happened since the last call (``gcs.fleet.events``: uploaded, started, gave up, ...)."""
        out, self._events = self._events, []
        return out

    def plan(self, sysid: int) -> MissionPlan | None:
        """The plan of the newest mission wanted on ``sysid`` (None: none, or one read back)."""
        st = self.missions.get(sysid)
        return st.plan if st is not None else None

    # ---- commands -----------------------------------------------------------------
    def upload(self, sysid: int, plan: MissionPlan, in_flight: bool, now: float, comp: int = 1,
               urgent: bool = False, decided_at: float | None = None) -> Out:
        """Make ``plan`` (its items: item 0 = home) the vehicle's mission as ``plan.version``;
        supersedes any older one.

        ``urgent``: first send one MAV_CMD_DO_REPOSITION to the plan's first waypoint
        (``MissionPlan.targets``; GUIDED; one fast-retried command, so the
        vehicle stops following a mission that runs into a zone at once), then upload;
        while the upload runs ``step_guided`` sends it on waypoint by waypoint; once the
        mission is on board it is made current from the waypoint reached and resumed in AUTO."""
        st = self.missions.setdefault(sysid, MissionState())
        self.comp[sysid] = comp
        version = plan.version
        first = self.modes.autopilot_of(sysid).first_waypoint  # PX4 flies item 0: no home item
        st.wanted_version, st.wanted_items, st.in_flight = version, plan.items(in_flight, first), in_flight
        st.plan, st.decided_at = plan, decided_at
        st.attempts, st.retry_at = 0, None
        self.queues[sysid] = deque()
        self.running.pop(sysid, None)
        self.side.pop(sysid, None)
        st.urgent, st.guided_index = bool(urgent and plan.waypoints and not self.held), -1
        st.command_tries, st.command_retry = 0, None
        if not st.urgent:
            return self._start_upload(sysid, now)
        st.needs_auto, st.guided_index = True, 0
        self.repositions += 1
        return self._run(sysid, Job("reposition", self._reposition(sysid, plan.targets()[0]), version), now)

    def adopt(self, sysid: int, items: list[MissionItem], version: int, comp: int = 1) -> None:
        """Take a mission the vehicle already flies (read back by a restarted GCS) as
        ``version``: on board and active, so the next upload replaces it in flight."""
        self.forget(sysid)
        self.comp[sysid] = comp
        self.missions[sysid] = MissionState(wanted_version=version, wanted_items=list(items), in_flight=True,
                                            onboard_version=version, active_version=version)

    def forget(self, sysid: int) -> None:
        """Drop everything about a vehicle's missions (it restarted with none on board)."""
        self.missions.pop(sysid, None)
        self.queues.pop(sysid, None)
        self.running.pop(sysid, None)
        self.side.pop(sysid, None)

    def on_hold(self, now: float) -> Out:
        """The swarm was just held (``ModeKeeper.hold``). While held no job may move a vehicle:
        queued, running or retried mode commands (AUTO), MISSION_STARTs and repositions are
        dropped, no new ones are made, and an upload that lands is only made current (the
        vehicle stays in LOITER until the operator's resume sends AUTO)."""
        out: Out = []
        self.side.clear()
        for sysid, st in self.missions.items():
            self.queues[sysid] = deque(j for j in self.queues.get(sysid, ()) if j.kind in ("upload", "set_current"))
            st.command_retry = None
            job = self.running.get(sysid)
            if job is not None and job.kind in ("mode", "command", "reposition"):
                del self.running[sysid]
                if job.kind == "reposition" and job.version == st.wanted_version:
                    out += self._start_upload(sysid, now)  # the upload still goes, without the reposition
            if not self.busy(sysid) and st.onboard_version == st.wanted_version and st.active_version != st.wanted_version:
                st.active_version, st.needs_auto, st.guided_index = st.onboard_version, False, -1  # on board, no AUTO
        return out

    def step_guided(self, sysid: int, now: float) -> Out:
        """The vehicle reached its reposition point while its upload still runs (or waits
        to be retried): send it on to the next waypoint of the new mission."""
        st = self.missions.get(sysid)
        job = self.running.get(sysid)
        uploading = (job is not None and job.kind == "upload") or (job is None and st is not None and st.retry_at is not None)
        targets = st.plan.targets() if st is not None and st.urgent and st.plan is not None else []
        if self.held or st is None or not uploading or st.guided_index < 0 or st.guided_index + 1 >= len(targets) or sysid in self.side:
            return []
        st.guided_index += 1
        self.repositions += 1
        cmd = self.side[sysid] = self._reposition(sysid, targets[st.guided_index])
        return [(sysid, m) for m in cmd.start(now)] + self._collect_side(sysid)

    def guided_index(self, sysid: int) -> int | None:
        """The waypoint (0-based) a repositioned vehicle was last sent to, while its mission uploads."""
        st = self.missions.get(sysid)
        return st.guided_index if st is not None and st.needs_auto and st.guided_index >= 0 else None

    def resume_auto(self, sysid: int, now: float) -> Out:
        """Tell an idle vehicle that has our mission on board to fly it (mode AUTO): for one
        left in GUIDED, say by a reposition that arrived late."""
        st = self.missions.get(sysid)
        if self.held or st is None or self.busy(sysid) or st.active_version == 0:
            return []
        self.resumes += 1
        return self._run(sysid, self._auto(sysid, st.wanted_version), now)

    def guided_waypoint(self, sysid: int) -> tuple[float, float] | None:
        """The waypoint (local m) a repositioned vehicle was last sent to, while its mission uploads."""
        k, plan = self.guided_index(sysid), self.plan(sysid)
        return plan.waypoints[k] if k is not None and plan is not None and k < len(plan.waypoints) else None

    def _auto(self, sysid: int, version: int) -> Job:
        """Mode AUTO as a step of the chain: the mode keeper makes the command and owns its tries."""
        return Job("mode", self.modes.command(sysid, self.comp.get(sysid, 1), self.modes.autopilot_of(sysid).auto,
                                               MISSION_RETRY), version)

    def _reposition(self, sysid: int, where: tuple[int, int, float]) -> OneCommand:
        """DO_REPOSITION, param 2 MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (PX4 switches to Hold only
        with it, Commander.cpp); the altitude in the autopilot's frame (PX4: AMSL, GLOBAL_INT).
        Param 1 is the ground speed the vehicle is told (``speed_of``; -1, its default, when none):
        PX4's navigator flies a reposition at param 1, and one without it at MPC_XY_CRUISE
        (docs/sources/px4-behaviour.md, 5), which the speed keeper could not undo while a swarm's
        vehicles were stepped on in Hold; ArduCopter ignores it (GCS_MAVLink_Copter.cpp
        ``handle_command_int_do_reposition``), and the speed keeper tells it on its GUIDED entry."""
        ap = self.modes.autopilot_of(sysid)
        lat_e7, lon_e7, alt_m = where
        at = (lat_e7, lon_e7, ap.command_alt(alt_m, self.ground_amsl(sysid)))
        speed = self.speed_of(sysid)
        param1 = float(speed) if speed is not None and math.isfinite(speed) and speed > 0 else -1.0
        return self._command(sysid, DIALECT.MAV_CMD_DO_REPOSITION, (param1, 1.0, 0.0, math.nan), at,
                             ap.reposition_frame())

    def _start_upload(self, sysid: int, now: float) -> Out:
        st = self.missions[sysid]
        up = MissionUpload(sysid, self.comp.get(sysid, 1), st.wanted_items, *self.own,
                           timeouts=transfer_timeouts(*self.link_quality(sysid)))
        st.attempts += 1
        if st.attempts > 1:
            self.retries += 1
        return self._run(sysid, Job("upload", up, st.wanted_version), now)

    def _after_upload(self, sysid: int, version: int, now: float) -> Out:
        st = self.missions[sysid]
        comp = self.comp.get(sysid, 1)
        q = self.queues.setdefault(sysid, deque())
        fast = transfer_timeouts(*self.link_quality(sysid))
        self.side.pop(sysid, None)  # no reposition may arrive after the AUTO below
        wp_seq = self.modes.autopilot_of(sysid).waypoint_seq  # waypoint k's item (ArduPilot k + 1, PX4 k)
        if self.held:  # on board and current, no AUTO: the operator's resume sends that
            seq = wp_seq(max(st.guided_index, 0) if st.needs_auto else 0)
            q.append(Job("set_current", MissionSetCurrent(sysid, comp, seq, *self.own, timeouts=fast), version))
        elif st.needs_auto:  # repositioned: go on from the waypoint it was sent to, in AUTO
            seq = wp_seq(max(st.guided_index, 0))
            q.append(Job("set_current", MissionSetCurrent(sysid, comp, seq, *self.own, timeouts=fast), version))
            q.append(self._auto(sysid, version))
        elif st.in_flight:
            q.append(Job("set_current", MissionSetCurrent(sysid, comp, wp_seq(0), *self.own, timeouts=fast), version))
        else:
            q.append(self._auto(sysid, version))
            q.append(Job("command", self._command(sysid, DIALECT.MAV_CMD_MISSION_START, (0, 0)), version))
        return self._next(sysid, now)

    def _command(self, sysid: int, command: int, params: tuple[float, ...],
                 position: tuple[int, int, float] | None = None, frame: int | None = None) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        return OneCommand(sysid, self.comp.get(sysid, 1), command, p, *self.own,
                          timeouts=command_timeouts(*self.link_quality(sysid)), position=position, frame=frame)

    # ---- I/O entry points ---------------------------------------------------------
    def handle_message(self, sysid: int, msg: Any, now: float) -> Out:
        """A message heard from ``sysid``: only that vehicle's running job sees it."""
        out: Out = []
        side = self.side.get(sysid)
        if side is not None:
            out += [(sysid, m) for m in side.handle_message(msg, now)] + self._collect_side(sysid)
        job = self.running.get(sysid)
        if job is None:
            return out
        out += [(sysid, m) for m in job.machine.handle_message(msg, now)]
        return out + self._collect(sysid, now)

    def handle_timer(self, now: float) -> Out:
        out: Out = []
        for sysid, sent in fire_due(self.side, now):
            out += sent + self._collect_side(sysid)
        for sysid, sent in fire_due({s: job.machine for s, job in self.running.items()}, now):
            out += sent + self._collect(sysid, now)
        for sysid, st in self.missions.items():
            if st.retry_at is not None and now >= st.retry_at and sysid not in self.running:
                st.retry_at = None
                out += self._start_upload(sysid, now)
            if st.command_retry is not None and now >= st.command_retry[0] and sysid not in self.running:
                job, st.command_retry = st.command_retry[1], None
                out += self._run(sysid, job, now)
        return out

    def next_timer(self) -> float | None:
        times = [t for job in self.running.values() if (t := job.machine.next_timer()) is not None]
        times += [st.retry_at for st in self.missions.values() if st.retry_at is not None]
        times += [st.command_retry[0] for st in self.missions.values() if st.command_retry is not None]
        times += [t for side in self.side.values() if (t := side.next_timer()) is not None]
        return min(times, default=None)

    # ---- internals ----------------------------------------------------------------
    def _collect_side(self, sysid: int) -> Out:
        """A side reposition ends with its ACK or its last retry; either way it is done."""
        side = self.side.get(sysid)
        if side is not None and side.poll_events():
            del self.side[sysid]
        return []

    def _run(self, sysid: int, job: Job, now: float) -> Out:
        self.running[sysid] = job
        out = [(sysid, m) for m in job.machine.start(now)]
        return out + self._collect(sysid, now)

    def _next(self, sysid: int, now: float) -> Out:
        q = self.queues.get(sysid)
        if not q:
            return []
        return self._run(sysid, q.popleft(), now)

    def _collect(self, sysid: int, now: float) -> Out:
        job = self.running.get(sysid)
        if job is None:
            return []
        out: Out = []
        for ev in job.machine.poll_events():
            out += self._on_event(sysid, job, ev, now)
        return out

    def _on_event(self, sysid: int, job: Job, ev: Any, now: float) -> Out:
        st = self.missions[sysid]
        self.retries += int(getattr(ev, "retries", 0) or 0)
        if self.running.get(sysid) is job:
            del self.running[sysid]
        if job.version != st.wanted_version:
            return self._next(sysid, now)  # superseded meanwhile
        if job.kind == "reposition":  # done or not, the upload goes next (it is what matters)
            if succeeded(ev):
                self._events.append(Repositioned(sysid, job.version, _since(st.decided_at, now)))
            else:
                self._events.append(RepositionFailed(sysid, job.version))
            return self._start_upload(sysid, now)
        if isinstance(ev, UploadCompleted):
            self.done += 1
            st.onboard_version = job.version
            self._events.append(MissionUploaded(sysid, job.version, _since(st.decided_at, now), ev.retries,
                                                ev.elapsed_s, max(st.attempts, 1)))
            return self._after_upload(sysid, job.version, now)
        if isinstance(ev, UploadFailed):
            return self._upload_failed(sysid, st, ev, now)
        if succeeded(ev):
            st.command_tries = 0
            if not self.queues.get(sysid):
                st.active_version = job.version
                st.needs_auto, st.guided_index = False, -1
                self._events.append(MissionStarted(sysid, job.version))
            return self._next(sysid, now)
        if isinstance(ev, ModeNotSet):  # AUTO failed every try the mode keeper gave it
            self.failures += ev.attempts
            return self._give_up(sysid, st, job)
        # a start/set-current command failed: try that step again after a pause, a few times
        self.failures += 1
        st.command_tries += 1
        if st.command_tries >= COMMAND_TRIES:
            return self._give_up(sysid, st, job)
        pause = COMMAND_RETRY_S * 2 ** (st.command_tries - 1)
        st.command_retry = (now + pause, Job(job.kind, fresh(job.machine), job.version))
        return []

    def _give_up(self, sysid: int, st: MissionState, job: Job) -> Out:
        st.command_tries = 0
        self.queues[sysid] = deque()
        self._events.append(UploadGaveUp(sysid, job.version))
        return []

    def _upload_failed(self, sysid: int, st: MissionState, ev: UploadFailed, now: float) -> Out:
        self.failures += 1
        st.failures += 1
        self._events.append(UploadAttemptFailed(sysid, st.wanted_version, ev.reason))
        st.retry_at = now + upload_backoff_s(st.attempts)
        return []

    @property
    def counters(self) -> dict[str, int]:
        """missions accepted, retries (resends + loop re-attempts), failures, in flight."""
        return {"done": self.done, "retries": self.retries, "failed": self.failures, "in_flight": len(self.running),
                "repositions": self.repositions}

    def active_version(self, sysid: int) -> int:
        st = self.missions.get(sysid)
        return st.active_version if st else 0

    def busy(self, sysid: int) -> bool:
        st = self.missions.get(sysid)
        return sysid in self.running or bool(st and (st.retry_at is not None or st.command_retry is not None))


def _since(decided_at: float | None, now: float) -> float | None:
    """Wall seconds from the tick that decided a mission to ``now`` (None: no tick decided it)."""
    return None if decided_at is None else max(now - decided_at, 0.0)
