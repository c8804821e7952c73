"""What the GCS knows of one vehicle, built from the MAVLink messages it hears.

A vehicle is identified by its system id, whatever link it is heard on: one link may
carry several vehicles (a router, a radio) and several links may lead to one vehicle
(redundant radios). Two *different* vehicles claiming one system id (different
``AUTOPILOT_VERSION`` uids, or telemetry from two links that cannot be the same
airframe: positions far apart or boot clocks that disagree) are a conflict: reported,
never merged. One frame is not evidence (issue 13: a single forged position once took a
vehicle out of ``live()`` for good): ``CONFLICT_EVIDENCE`` disagreeing reports in a row
flag it, and a conflict with no fresh evidence for ``CONFLICT_EXPIRE_S`` wall seconds
expires (the rival link is forgotten, an alert says so). No I/O here: ``handle`` takes a decoded message, the link's label and the
wall time; positions go into the local frame of ``models.world.geo.Home``.

A vehicle that restarts (its process or autopilot rebooted) comes back with its boot
clock near 0. Two reports in a row behind the newest one by more than
``REBOOT_BACK_S`` are a restart (one stale or forged frame is not): ``reboots`` counts
them, and the vehicle's time goes on from where it was (``t_s`` = boot time + an offset),
so the swarm's clock, which the control loop follows, never runs backwards. A reading
more than ``FORWARD_JUMP_S`` ahead of the newest is suspect the same way: its frame is
set aside until a second one confirms the jump (one far-future ``time_boot_ms`` once
faked a reboot and inflated the measured clock rate a millionfold).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink import mavutil

from gcs.control.decision import LossTrend
from gcs.fleet.loss import LossWindows
from gcs.fleet.plan import from_e7
from gcs.fleet.radio import RadioReading, reading
from gcs.protocol.linkstats import SequenceLossCounter
from gcs.protocol.rtt import RttEstimator
from models.world.geo import Home
from models.world.measurement import RATE_DT_S, rate_from_history

ARMED_FLAG = mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
# Two sources of one sysid further apart than this at once are two airframes (m).
CONFLICT_DISTANCE_M = 30.0
# ... or whose boot clocks differ by more than this (s).
CONFLICT_CLOCK_S = 5.0
# A boot clock this far behind the newest report (s) is a restart, once confirmed.
REBOOT_BACK_S = 1.0
# The timeout before a vehicle has answered anything (s, wall): RFC 6298 says 1 s for the
# Internet; a telemetry radio answers in tens of ms, and the estimator backs off on its own
# where the link is slower (a satellite hop), so the first commands need not wait so long.
INITIAL_RTO_S = 0.5
# A boot clock this far ahead of the newest report (s) waits for a second report to confirm it:
# longer than any gap a jammed link leaves in the streams, far shorter than a forged clock.
FORWARD_JUMP_S = 60.0
# Disagreeing reports in a row from a second link that make a sysid conflict.
CONFLICT_EVIDENCE = 3
# A conflict with no fresh evidence for this long (wall s) expires.
CONFLICT_EXPIRE_S = 10.0
# Alerts a vehicle keeps (the service keeps its own record of every one it published).
MAX_ALERTS = 32


@dataclass
class Fix:
    """One position report in the local frame. t_s is vehicle time (time_boot_ms / 1000)."""

    t_s: float
    x: float
    y: float
    alt_m: float
    lat: float
    lon: float
    vx: float
    vy: float


@dataclass
class Source:
    """One link on which a sysid is heard."""

    link: str
    last_wall_s: float
    uid: int | None = None
    boot_offset_s: float | None = None  # wall - vehicle clock at the last report
    last_xy: tuple[float, float] | None = None
    loss: Any = field(default_factory=SequenceLossCounter)
    windows: LossWindows = field(default_factory=LossWindows)  # the same counts by window of vehicle time
    disagreements: int = 0  # reports in a row that cannot be the primary's airframe


def dpdt_from_history(history: deque[tuple[float, float]], span_s: float = RATE_DT_S) -> float:
    """dP/dt (1/s): ``models.world.measurement.rate_from_history`` of the newest measurement and
    the one closest to ``span_s`` vehicle seconds before it (0 until there are two)."""
    if len(history) < 2:
        return 0.0
    t1, p1 = history[-1]
    best = min(list(history)[:-1], key=lambda h: abs((t1 - h[0]) - span_s))
    dt = t1 - best[0]
    return 0.0 if dt <= 1e-6 else float(rate_from_history(p1, best[1], dt))


class Vehicle:
    """The latest state of one system id. ``alerts`` collects conflict reports (strings)."""

    def __init__(self, sysid: int, home: Home, comp_id: int = 1) -> None:
        self.sysid = sysid
        self.comp_id = comp_id
        self.home = home
        self.sources: dict[str, Source] = {}
        self.primary: str | None = None
        self.fix: Fix | None = None
        self.t_s = 0.0  # latest vehicle time seen (s)
        self.p = 0.0
        self.p_source = "link-loss"
        self.reported_p_t_s: float | None = None
        self.window_packets: int | None = None  # JAM_N: packets per window of its reported JAM_P
        self.loss_packets: int | None = None  # frames its link-loss P was counted over (gcs.fleet.loss)
        self.p_history: deque[tuple[float, float]] = deque(maxlen=64)
        self.radio: RadioReading | None = None  # its radio's newest RADIO_STATUS (gcs.fleet.radio)
        self.custom_mode = -1
        self.mode = "UNKNOWN"
        self.autopilot_kind: int | None = None  # HEARTBEAT.autopilot (MAV_AUTOPILOT_*): its personality
        self.ground_amsl_m: float | None = None  # home's altitude above sea level, from GLOBAL_POSITION_INT (m)
        self.armed = False
        self.mission_seq = -1
        self.mission_total = 0
        self.reached_seq = -1
        # round trips of the requests it answered (every command and transfer feeds it): the
        # timeouts of everything sent to it are paced by this (RFC 6298, gcs.protocol.rtt)
        self.rtt = RttEstimator(initial_rto_s=INITIAL_RTO_S)
        self.lost = False
        self.conflict: str | None = None
        self.alerts: deque[str] = deque(maxlen=MAX_ALERTS)  # the newest (issue 13: nothing unbounded)
        self.heartbeats = 0
        self.reboots = 0  # restarts seen (boot clock went back)
        self._clock_offset_s = 0.0  # added to the boot clock: vehicle time across restarts (s)
        self._last_boot_s: float | None = None  # newest boot-clock reading (s)
        self._back_boot_s: float | None = None  # a reading behind it, waiting for confirmation (s)
        self._ahead_boot_s: float | None = None  # a reading far ahead of it, waiting likewise (s)
        self._rival: str | None = None  # the link whose reports made the conflict
        self._conflict_seen_s = 0.0  # wall time of the conflict's newest evidence

    # ---- ingest -------------------------------------------------------------------
    def handle(self, msg: Any, link: str, wall_s: float) -> None:
        """Update from one decoded message heard on ``link`` at wall time ``wall_s`` (s)."""
        src = self._source(link, wall_s)
        src.loss.observe(msg.get_seq())
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)  # one dict lookup, not a getattr on a built name per message
        if handler is not None and (link == self.primary or kind == "AUTOPILOT_VERSION"):
            handler(self, msg, src, wall_s)
        elif kind == "GLOBAL_POSITION_INT":
            self._check_second_source(msg, src, wall_s)

    def _source(self, link: str, wall_s: float) -> Source:
        src = self.sources.get(link)
        if src is None:
            src = self.sources[link] = Source(link, wall_s)
            if self.primary is None:
                self.primary = link
        src.last_wall_s = wall_s
        return src

    def failover(self, wall_s: float, quiet_s: float) -> None:
        """Use another link when the primary has been quiet for ``quiet_s`` wall seconds."""
        self._expire_conflict(wall_s)
        if self.primary is None or self.conflict:
            return
        cur = self.sources[self.primary]
        if wall_s - cur.last_wall_s < quiet_s:
            return
        best = max(self.sources.values(), key=lambda s: s.last_wall_s)
        if best.link != self.primary and wall_s - best.last_wall_s < quiet_s:
            self.primary = best.link

    def _on_heartbeat(self, msg: Any, src: Source, wall_s: float) -> None:
        self.heartbeats += 1
        self.custom_mode = int(msg.custom_mode)
        self.autopilot_kind = int(msg.autopilot)
        self.armed = bool(msg.base_mode & ARMED_FLAG)
        try:
            self.mode = mavutil.mode_string_v10(msg)
        except Exception:  # an autopilot pymavlink has no mode table for
            self.mode = str(msg.custom_mode)

    def _clock(self, boot_s: float) -> float | None:
        """Vehicle time (s) of a boot-clock reading, None while it is a suspect jump ahead;
        notices a restart (module docstring)."""
        last = self._last_boot_s
        if last is not None and boot_s > last + FORWARD_JUMP_S:
            ahead, self._ahead_boot_s = self._ahead_boot_s, boot_s
            if ahead is None or not ahead - REBOOT_BACK_S <= boot_s <= ahead + FORWARD_JUMP_S:
                return None  # one frame far ahead: stale, corrupt or forged until another follows
        self._ahead_boot_s = None
        if last is None or boot_s >= last - REBOOT_BACK_S:
            self._last_boot_s = boot_s if last is None else max(last, boot_s)
            self._back_boot_s = None
            return boot_s + self._clock_offset_s
        back = self._back_boot_s
        if back is None or not back - REBOOT_BACK_S <= boot_s:
            self._back_boot_s = boot_s  # one frame behind: stale or forged until another follows
            return boot_s + self._clock_offset_s
        self.reboots += 1
        self._clock_offset_s = self.t_s - back + 1e-3
        self._last_boot_s, self._back_boot_s = boot_s, None
        self.mission_seq, self.mission_total, self.reached_seq = -1, 0, -1
        self.p_history.clear()
        return boot_s + self._clock_offset_s

    def _on_global_position_int(self, msg: Any, src: Source, wall_s: float) -> None:
        t_s = self._clock(msg.time_boot_ms / 1000.0)
        if t_s is None:
            return
        lat, lon = from_e7(msg.lat, msg.lon)
        x, y = self.home.to_local(lat, lon)
        # MAVLink: vx is north, vy is east (cm/s); the local frame is x east, y north.
        self.fix = Fix(t_s, x, y, msg.relative_alt / 1000.0, lat, lon, msg.vy / 100.0, msg.vx / 100.0)
        self.ground_amsl_m = (msg.alt - msg.relative_alt) / 1000.0  # PX4 is told AMSL altitudes
        self.t_s = max(self.t_s, t_s)
        src.last_xy = (x, y)
        src.boot_offset_s = wall_s - t_s
        src.windows.observe(t_s, src.loss.span, src.loss.received_total)
        if self.reported_p_t_s is None or t_s - self.reported_p_t_s > 5.0:
            self._use_link_loss(src, t_s)

    def _on_named_value_float(self, msg: Any, src: Source, wall_s: float) -> None:
        name = msg.name.rstrip("\x00") if isinstance(msg.name, str) else msg.name.decode(errors="replace").rstrip("\x00")
        t_s = self._clock(msg.time_boot_ms / 1000.0)
        if t_s is None:
            return
        if name == "JAM_P" and math.isfinite(msg.value):
            self.p = min(max(float(msg.value), 0.0), 1.0)
            self.p_source = "reported"
            self.reported_p_t_s = t_s
            self._push_p(t_s, self.p)
        elif name == "JAM_N" and msg.value >= 1:
            self.window_packets = int(msg.value)

    def _on_radio_status(self, msg: Any, src: Source, wall_s: float) -> None:
        r = reading(msg, self.t_s)
        if r is not None and self.fix is not None:  # a reading belongs to a position
            self.radio = r

    def _use_link_loss(self, src: Source, t_s: float) -> None:
        """P from the link's own loss: the share over the newest window (``gcs.fleet.loss``),
        ``loss_packets`` the frames it was counted over; the 200-frame share until then."""
        if src.windows.ready:
            lost, sent = src.windows.recent()
            self.p, self.loss_packets = (lost / sent if sent else 0.0), (sent or None)
        else:
            self.p, self.loss_packets = float(src.loss.loss or 0.0), (src.loss.expected or None)
        self.p_source = "link-loss"
        if not self.p_history or t_s - self.p_history[-1][0] >= 0.25:
            self._push_p(t_s, self.p)

    def _push_p(self, t_s: float, p: float) -> None:
        if self.p_history and t_s < self.p_history[-1][0]:
            self.p_history.clear()  # the vehicle rebooted
        self.p_history.append((t_s, p))

    def _on_mission_current(self, msg: Any, src: Source, wall_s: float) -> None:
        self.mission_seq = int(msg.seq)
        self.mission_total = int(getattr(msg, "total", 0) or 0)

    def _on_mission_item_reached(self, msg: Any, src: Source, wall_s: float) -> None:
        self.reached_seq = max(self.reached_seq, int(msg.seq))

    def _on_autopilot_version(self, msg: Any, src: Source, wall_s: float) -> None:
        uid = int(msg.uid) or None
        src.uid = uid
        uids = {s.uid for s in self.sources.values() if s.uid is not None}
        if len(uids) > 1:
            rival = next(s.link for s in self.sources.values() if s.uid is not None and s.uid != uid) \
                if src.link == self.primary else src.link
            self._flag_conflict(f"sysid {self.sysid}: two AUTOPILOT_VERSION uids {sorted(uids)} on links {sorted(self.sources)}",
                                rival, wall_s)

    def _check_second_source(self, msg: Any, src: Source, wall_s: float) -> None:
        """Telemetry for this sysid on a non-primary link: same airframe, or a second vehicle?"""
        lat, lon = from_e7(msg.lat, msg.lon)
        src.last_xy = self.home.to_local(lat, lon)
        src.boot_offset_s = wall_s - msg.time_boot_ms / 1000.0
        prim = self.sources.get(self.primary or "")
        if prim is None or prim.last_xy is None or prim.boot_offset_s is None:
            return
        if wall_s - prim.last_wall_s > 1.0:
            return  # not simultaneous: cannot compare
        same_uid = prim.uid is not None and prim.uid == src.uid
        far = math.dist(prim.last_xy, src.last_xy) > CONFLICT_DISTANCE_M
        clock = abs(prim.boot_offset_s - src.boot_offset_s) > CONFLICT_CLOCK_S
        if same_uid or not (far or clock):
            src.disagreements = 0
            return
        src.disagreements += 1
        if src.disagreements >= CONFLICT_EVIDENCE:
            why = f"{math.dist(prim.last_xy, src.last_xy):.0f} m apart" if far else "boot clocks disagree"
            self._flag_conflict(f"sysid {self.sysid}: two vehicles on links {self.primary} and {src.link} ({why})",
                                src.link, wall_s)

    def alert(self, text: str) -> None:
        """Report ``text`` once (``alerts``, which the service publishes)."""
        if text not in self.alerts:
            self.alerts.append(text)

    def _flag_conflict(self, text: str, rival: str, wall_s: float) -> None:
        if self.conflict is None:
            self.conflict, self._rival = text, rival
            self.alert(text)
        if rival == self._rival:
            self._conflict_seen_s = wall_s

    def _expire_conflict(self, wall_s: float) -> None:
        """Clear a conflict whose evidence stopped ``CONFLICT_EXPIRE_S`` ago; forget the rival link."""
        if self.conflict is None or wall_s - self._conflict_seen_s < CONFLICT_EXPIRE_S:
            return
        rival = self.sources.get(self._rival or "")
        if rival is not None and self._rival != self.primary and wall_s - rival.last_wall_s < CONFLICT_EXPIRE_S:
            if rival.uid is not None:
                self._conflict_seen_s = wall_s  # a second uid still heard: still two airframes
                return
        self.alert(f"sysid {self.sysid}: conflict over: nothing from link {self._rival} confirmed it "
                   f"for {CONFLICT_EXPIRE_S:g} s")
        if self._rival != self.primary:
            self.sources.pop(self._rival or "", None)
        self.conflict, self._rival = None, None

    # ---- views --------------------------------------------------------------------
    @property
    def dpdt(self) -> float:
        """dP/dt (1/s) over about one second of vehicle time."""
        return dpdt_from_history(self.p_history)

    @property
    def link_loss(self) -> float:
        src = self.sources.get(self.primary or "")
        return float(src.loss.loss or 0.0) if src is not None else 0.0

    @property
    def p_packets(self) -> int | None:
        """How many packets the P in use was measured over (JAM_N, or the link-loss window)."""
        return self.window_packets if self.p_source == "reported" else self.loss_packets

    @property
    def loss_trend(self) -> LossTrend | None:
        """The primary link's loss by window (``gcs.fleet.loss``), None until one is counted."""
        src = self.sources.get(self.primary or "")
        return src.windows.trend() if src is not None and src.windows.ready else None

    @property
    def link_state(self) -> str:
        if self.lost:
            return "lost"
        return "degraded" if max(self.p, self.link_loss) > 0.1 else "ok"

    @property
    def clock_in_doubt(self) -> bool:
        """A boot-clock reading behind the newest one waits for confirmation (a restart,
        or one stale frame): what the last frames say of the vehicle may be either."""
        return self._back_boot_s is not None

    @property
    def airborne_alt_m(self) -> float:
        return self.fix.alt_m if self.fix is not None else 0.0

    def position(self) -> tuple[float, float] | None:
        return (self.fix.x, self.fix.y) if self.fix is not None else None

    @property
    def rtt_s(self) -> float | None:
        """The smoothed round-trip time (s), None before the first answer."""
        return self.rtt.srtt_s


# message type -> Vehicle handler (the ``_on_<type>`` methods)
_HANDLERS: dict[str, Any] = {
    name[4:].upper(): fn for name, fn in vars(Vehicle).items() if name.startswith("_on_") and callable(fn)
}
