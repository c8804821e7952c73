"""One simulated vehicle's MAVLink side: decode, dispatch, answer (sans socket).

The vehicle takes decoded messages with the simulated time ``now`` (flight logic,
telemetry) and the wall time ``wall`` (mission protocol timeouts: the network does
not speed up, DESIGN "Time") and returns the messages to send. Bytes in and out go
through ``parse`` and ``encode``; the server moves them over UDP and the jammed link.

Hostile input is dropped and counted in ``counts`` (``COUNTER_NAMES``): datagrams with
no valid frame, bad CRCs, truncated frames, unknown message ids, frames from system 0,
messages for another system, absurd values, refused mission messages and, with
signing (``enable_signing``), frames refused as unsigned, badly signed or replayed.
Where signing is required only a validly signed frame may claim the reply address.
"""
from __future__ import annotations

import math
from collections import Counter
from typing import Any

from gcs.protocol import framing
from gcs.protocol.mission import DIALECT as M
from gcs.protocol.mission import CurrentSet, MissionCleared, MissionUploaded
from gcs.protocol.signing import SigningConfig, SigningStats, advance, configure
from models.world.geo import Home
from sitl_stub import command_server
from sitl_stub.autopilot import Autopilot
from sitl_stub.link import JammedLink
from sitl_stub.mission import mission_server
from sitl_stub.px4 import Px4Autopilot
from sitl_stub.telemetry import StreamTable
from sitl_stub.world import World

COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1
# The scenario's ``swarm.autopilot`` names: which flight logic a vehicle shows
PERSONALITIES: dict[str, type[Autopilot]] = {"ardupilot": Autopilot, "px4": Px4Autopilot}
# SET_POSITION_TARGET_*: type_mask bits that ignore x, y, z (common.xml POSITION_TARGET_TYPEMASK)
_IGNORE_POSITION = 0b111
# A few ArduCopter parameters, so ground stations that fetch parameters get an answer.
PARAMS: tuple[tuple[str, float], ...] = (
    ("FORMAT_VERSION", 120.0), ("SYSID_THISMAV", 0.0), ("WPNAV_SPEED", 1000.0), ("WPNAV_RADIUS", 200.0),
    ("WPNAV_ACCEL", 250.0), ("RTL_ALT", 1500.0), ("PILOT_SPEED_UP", 250.0), ("LAND_SPEED", 150.0),
    ("ARMING_CHECK", 1.0),
)
# What ``counters()`` reports, always all of them (frames or datagrams each)
COUNTER_NAMES = (
    "datagrams", "link_lost", "invalid", "bad_crc", "malformed", "truncated", "unknown_msgid", "bad_source",
    "not_for_me", "absurd_values", "handler_errors", "mission_refused", "mission_ignored",
    "good_signature", "bad_signature", "replayed", "unsigned", "unsigned_allowed",
)


class Vehicle:
    """System ``sysid`` (= index + 1): autopilot, mission server, radio and MAVLink codec."""

    def __init__(self, index: int, world: World, home: Home, streams: StreamTable, link: JammedLink,
                 flight_alt_m: float, autopilot: str = "ardupilot") -> None:
        self.i = index
        self.sysid = index + 1
        self.world = world
        self.home = home
        self.streams = streams
        self.link = link
        self.ap = PERSONALITIES[autopilot](world, index, home, flight_alt_m)  # modes, arming, take-off
        self.mission = mission_server(self.sysid, COMPONENT_ID, autopilot)  # its mission protocol rules
        self.peer: tuple[str, int] | None = None  # where the last valid frame came from
        self.last_yaw = 0.0
        self.rx_invalid = 0  # datagrams with no valid MAVLink frame
        self.counts: Counter[str] = Counter()  # hostile or broken input, by kind (COUNTER_NAMES)
        self.require_signing = False
        self.signing: SigningStats | None = None
        self.last_command: tuple[Any, int, float] | None = None  # (sender+command, result, sim s)
        self._tx = M.MAVLink(None, srcSystem=self.sysid, srcComponent=COMPONENT_ID)
        self._rx = M.MAVLink(None)
        self._rx.robust_parsing = True
        self._handlers = {
            "COMMAND_LONG": self._on_command, "COMMAND_INT": self._on_command, "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target, "TIMESYNC": self._on_timesync,
            "PARAM_REQUEST_LIST": self._on_param_list, "PARAM_REQUEST_READ": self._on_param_read,
            "PARAM_SET": self._on_param_set,
        }
        # the personality's cruise parameter (WPNAV_SPEED or MPC_XY_CRUISE) in WPNAV_SPEED's place
        self.params = {(self.ap.cruise.param_name if k == "WPNAV_SPEED" else k): v for k, v in PARAMS}
        self.params["SYSID_THISMAV"] = float(self.sysid)
        self.params[self.ap.cruise.param_name] = self.ap.cruise.param_value()

    @property
    def flight_s(self) -> float:
        """Seconds flown so far (drains the battery)."""
        return float(self.world.flight_s[self.i])

    # --- signing ----------------------------------------------------------------------
    def enable_signing(self, cfg: SigningConfig, now_unix_s: float) -> None:
        """Sign every frame sent; check signatures of what arrives (``cfg.require``: refuse the rest)."""
        configure(self._tx, cfg, now_unix_s)
        self.signing = configure(self._rx, cfg, now_unix_s)
        self.require_signing = cfg.require

    def advance_signing(self, now_unix_s: float) -> None:
        """Keep the signing clocks on the wall clock (``now_unix_s``, Unix seconds)."""
        if self.signing is not None:
            advance(self._tx, now_unix_s)
            advance(self._rx, now_unix_s)

    def claims_peer(self, msgs: list[Any]) -> bool:
        """Whether these frames may take over the reply address (validly signed, where required)."""
        return bool(msgs) and (not self.require_signing or any(getattr(m, "_signed", False) for m in msgs))

    def counters(self) -> dict[str, int]:
        """What arrived that was dropped or refused, by kind (``COUNTER_NAMES``), plus datagrams seen."""
        c = {k: int(self.counts[k]) for k in COUNTER_NAMES}
        c["link_lost"] = self.link.rx_lost
        c["mission_ignored"] = self.mission.ignored
        c["mission_duplicates"] = self.mission.duplicates
        if self.signing is not None:
            c.update(self.signing.as_dict())
        return c

    # --- bytes ------------------------------------------------------------------------
    def parse(self, datagram: bytes) -> list[Any]:
        """The valid MAVLink frames in one datagram (garbage, bad CRCs and refused signatures are dropped).

        A datagram that yields none is counted once, under the first reason found
        (signature refusals are counted by the signing check).
        """
        good: list[Any] = []
        pos = framing.next_start(datagram, 0)
        verdict = "malformed" if pos != 0 else None  # junk before the first frame, or no frame at all
        for _ in range(framing.MAX_CANDIDATES):
            if pos < 0:
                break
            end = framing.frame_end(datagram, pos)
            if end is None:
                verdict = verdict or "truncated"  # the datagram ends inside the frame
                pos = framing.next_start(datagram, pos + 1)
                continue
            m = self._decode(datagram[pos:end])
            reason = _rejection(m)
            if reason is None:
                good.append(m)
            verdict = verdict or reason
            # a whole frame (good, unknown id, bad source) is passed; anything else may hide one
            whole = reason in (None, "unknown_msgid", "bad_source")
            pos = framing.next_start(datagram, end if whole else pos + 1)
        if not good:
            self.rx_invalid += 1
            self.counts["invalid"] += 1
            if verdict is not None and verdict != "signature":
                self.counts[verdict] += 1
        return good

    def _decode(self, frame: bytes) -> Any:
        """One whole frame through pymavlink (CRC, signature): the message, BAD_DATA, a verdict, or None.

        Unknown ids and bad CRCs are told apart first, at a tenth of pymavlink's cost.
        """
        cls = M.mavlink_map.get(framing.msg_id(frame))
        if cls is None:
            return "unknown_msgid"
        at = framing.crc_index(frame)
        if M.x25crc(frame[1:at] + bytes((cls.crc_extra,))).crc != int.from_bytes(frame[at:at + 2], "little"):
            return "bad_crc"
        rx = self._rx
        rx.buf, rx.buf_index, rx.expected_length = bytearray(), 0, M.HEADER_LEN_V1 + 2
        try:
            msgs = rx.parse_buffer(frame) or []
        except Exception:  # a daemon keeps running whatever arrives
            return None
        return msgs[0] if len(msgs) == 1 else None

    def encode(self, msg: Any) -> bytes:
        """Pack ``msg`` as a MAVLink 2 frame from this vehicle (advances the sequence number)."""
        buf = msg.pack(self._tx)
        self.skip_seq()
        return buf

    def skip_seq(self) -> None:
        """Advance the sequence number for a frame the radio lost (the GCS sees the gap)."""
        self._tx.seq = (self._tx.seq + 1) % 256

    # --- messages ---------------------------------------------------------------------
    def handle(self, msg: Any, now: float, wall: float) -> list[Any]:
        """Answer one decoded message; ``now`` simulated s, ``wall`` wall-clock s."""
        handler = self._handlers.get(msg.get_type())
        try:
            if handler is None:
                dup = self.mission.duplicates
                out = [m for m in self.mission.handle_message(msg, wall) if m.get_type() != "MISSION_CURRENT"]
                self._mission_events(now)
                # the answer to an item it already had (a resend) is the rules, not a refusal
                self.counts["mission_refused"] += sum(_refusing(m) for m in out) - (self.mission.duplicates - dup)
            elif self._for_me(msg):
                out = handler(msg, now)
            else:
                self.counts["not_for_me"] += 1
                out = []
        except (ArithmeticError, ValueError, TypeError, AttributeError, IndexError):
            self.counts["handler_errors"] += 1  # a daemon keeps running whatever arrives
            out = []
        return out + self.drain()

    def mission_timer(self, wall: float) -> list[Any]:
        """Run the mission protocol's timer (re-requests, cancel)."""
        out = self.mission.handle_timer(wall)
        self.mission.poll_events()
        return out

    def drain(self) -> list[Any]:
        """Messages the autopilot queued (MISSION_CURRENT, MISSION_ITEM_REACHED, STATUSTEXT)."""
        out, self.ap.outbox = self.ap.outbox, []
        self.mission.current_seq = min(self.ap.seq, max(len(self.mission.items) - 1, 0))
        return out

    def _for_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, COMPONENT_ID)

    def _mission_events(self, now: float) -> None:
        for ev in self.mission.poll_events():
            if isinstance(ev, MissionUploaded):
                self.ap.load_mission(ev.items, now)
            elif isinstance(ev, MissionCleared):
                self.ap.clear_mission()
            elif isinstance(ev, CurrentSet):
                self.ap.set_current(ev.seq, now)

    def _on_command(self, msg: Any, now: float) -> list[Any]:
        return command_server.execute(self, msg, now)

    def _on_set_mode(self, msg: Any, now: float) -> list[Any]:
        ok = bool(msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) and self.ap.set_mode(int(msg.custom_mode), now)
        result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_FAILED
        # ArduPilot acknowledges SET_MODE with a COMMAND_ACK whose command is the message id (11)
        return [M.MAVLink_command_ack_message(M.MAVLINK_MSG_ID_SET_MODE, result, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent())]

    def _on_position_target(self, msg: Any, now: float) -> list[Any]:
        if self.ap.mode == self.ap.GUIDED and (msg.type_mask & _IGNORE_POSITION) != _IGNORE_POSITION:
            lat, lon, alt = msg.lat_int / 1e7, msg.lon_int / 1e7, float(msg.alt)
            if not command_server.plausible_location(lat, lon, alt):
                self.counts["absurd_values"] += 1
                return []
            self.ap.reposition(lat, lon, alt, now)
        return []

    def _on_timesync(self, msg: Any, now: float) -> list[Any]:
        if msg.tc1 != 0:
            return []
        return [M.MAVLink_timesync_message(int(now * 1e9), msg.ts1)]

    # --- parameters (read-mostly) -----------------------------------------------------
    def _param_msg(self, name: str) -> Any:
        names = list(self.params)
        return M.MAVLink_param_value_message(name.encode(), self.params[name], M.MAV_PARAM_TYPE_REAL32,
                                             len(names), names.index(name))

    def _on_param_list(self, msg: Any, now: float) -> list[Any]:
        return [self._param_msg(n) for n in self.params]

    def _on_param_read(self, msg: Any, now: float) -> list[Any]:
        names = list(self.params)
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if name.rstrip("\x00") in self.params:
            return [self._param_msg(name.rstrip("\x00"))]
        if 0 <= msg.param_index < len(names):
            return [self._param_msg(names[msg.param_index])]
        return []

    def _on_param_set(self, msg: Any, now: float) -> list[Any]:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if name not in self.params or not math.isfinite(msg.param_value) or name == "SYSID_THISMAV":
            return [self._param_msg(name)] if name in self.params else []
        self.params[name] = float(msg.param_value)
        if name == self.ap.cruise.param_name:
            self.ap.cruise.set_param(self.params[name])
            self.params[name] = self.ap.cruise.param_value()  # within its range
        return [self._param_msg(name)]


def _refusing(msg: Any) -> bool:
    """A MISSION_ACK that refuses (NO_SPACE, DENIED, INVALID_*, ...)."""
    return msg.get_type() == "MISSION_ACK" and msg.type != M.MAV_MISSION_ACCEPTED



def _rejection(m: Any) -> str | None:
    """Why a decoded frame is dropped (a ``COUNTER_NAMES`` kind, or "signature"), or None to keep it."""
    if m is None:
        return "malformed"
    if isinstance(m, str):
        return m
    kind = m.get_type()
    if kind == "BAD_DATA":
        reason = str(getattr(m, "reason", ""))
        return "bad_crc" if "CRC" in reason else "signature" if "signature" in reason else "malformed"
    if kind.startswith("UNKNOWN_"):
        # pymavlink hands frames of unknown message ids over unchecked (it has no CRC
        # extra for them); an autopilot cannot validate those either, so they are junk
        return "unknown_msgid"
    if m.get_srcSystem() == 0:
        return "bad_source"  # system 0 is the broadcast address, never a sender
    return None
