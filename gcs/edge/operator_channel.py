"""Operator commands over zenoh: set target, hold, resume, abort to home, authenticated.

A command is a zenoh query on ``antijam/<swarm>/command`` whose payload is one JSON
object (``CommandRequest``)::

    {"schema": "antijam/command/1", "command": "set-target", "args": {"x": 250.0, "y": 10.0},
     "issued_at": 1718000000.25, "nonce": "3f9c...", "operator": "alice", "mac": "<hex>"}

``mac`` is HMAC-SHA256, with the swarm's key, over the canonical JSON of every other
field (``canonical_json``: keys sorted, no spaces, ASCII). A request is refused unless
its mac verifies, ``issued_at`` (unix seconds) is within ``FRESH_S`` of the GCS's clock
and its nonce was not seen before. Every request gets one reply (``CommandReply``) and
one log line (stderr, and a JSON-lines file when configured) naming the command, the
operator and the outcome; neither ever holds the key or the mac.

Split so that the control loop never waits on zenoh: ``Authenticator`` is the pure core
(bytes and ``now`` in, a verdict out); ``OperatorChannel``'s zenoh callback only
authenticates and queues; ``OperatorChannel.poll`` (on the control thread) runs the
handler and replies then, from that thread (zenoh-python 1.x lets a ``Query`` be
answered later, from any thread, while the object is held).
"""
from __future__ import annotations

import hashlib
import hmac
import json
import math
import queue
import secrets
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from gcs.protocol import signing

COMMAND_SCHEMA = "antijam/command/1"
REPLY_SCHEMA = "antijam/command-reply/1"
FRESH_S = 30.0  # issued_at may differ from the GCS's clock by this much (s)
REPLAY_CACHE = 4096  # nonces remembered; older ones are refused as stale instead
MAX_PAYLOAD_BYTES = 4096
QUEUE_SIZE = 64  # authenticated commands waiting for the control thread
Command = Literal["set-target", "hold", "resume", "abort"]
COMMANDS: tuple[str, ...] = ("set-target", "hold", "resume", "abort")
OPERATOR_PATTERN = r"^[A-Za-z0-9_.@\-]+$"


class OperatorError(ValueError):
    """Bad key material, arguments or answer; one line that never holds the key."""


# --- the swarm key -------------------------------------------------------------------

def load_swarm_key(path: str | None, env: Mapping[str, str]) -> bytes | None:
    """The swarm's 32-byte key, the one MAVLink signing uses (``gcs.protocol.signing``):
    the file at ``path`` (64 hex digits, or 32 raw bytes) when given, else
    ``$ANTIJAM_SWARM_KEY`` (hex), else ``$ANTIJAM_SWARM_PASSPHRASE`` (SHA-256, as MAVProxy),
    else None. Errors name the file or the variable, never the key."""
    try:
        return signing.load_swarm_key(path, env)
    except signing.SigningKeyError as e:
        raise OperatorError(str(e)) from None


# --- wire documents --------------------------------------------------------------------

class SetTargetArgs(BaseModel):
    """Arguments of ``set-target``: the new formation centre."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    x: float = Field(allow_inf_nan=False, description="local east (m)")
    y: float = Field(allow_inf_nan=False, description="local north (m)")


class NoArgs(BaseModel):
    """Arguments of ``hold``, ``resume`` and ``abort``: none."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class CommandRequest(BaseModel):
    """A request as sent; ``mac`` covers every other field."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    schema_: Literal["antijam/command/1"] = Field(alias="schema")
    command: Command
    args: dict[str, Any] = Field(default_factory=dict, description="per command: set-target {x, y} (m); others {}")
    issued_at: float = Field(allow_inf_nan=False, description="unix time the operator signed it (s)")
    nonce: str = Field(min_length=8, max_length=128, pattern=r"^[A-Za-z0-9_\-]+$")
    operator: str = Field(min_length=1, max_length=64, pattern=OPERATOR_PATTERN)
    mac: str = Field(pattern=r"^[0-9a-f]{64}$", description="HMAC-SHA256 hex of the canonical JSON")


class CommandReply(BaseModel):
    """The GCS's answer to one request."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    schema_: Literal["antijam/command-reply/1"] = Field(REPLY_SCHEMA, alias="schema")
    accepted: bool
    reason: str
    t: float = Field(description="unix time of the answer (s)")

    def to_json(self) -> bytes:
        return self.model_dump_json(by_alias=True).encode("utf-8")


def canonical_json(doc: Mapping[str, Any]) -> bytes:
    """The bytes the mac covers: ``doc`` without ``mac``, keys sorted, compact, ASCII."""
    body = {k: v for k, v in doc.items() if k != "mac"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode("ascii")


def mac_of(doc: Mapping[str, Any], key: bytes) -> str:
    """HMAC-SHA256 (hex) of ``canonical_json(doc)`` with ``key``."""
    return hmac.new(key, canonical_json(doc), hashlib.sha256).hexdigest()


def make_request(command: str, args: Mapping[str, Any], key: bytes, operator: str, now: float,
                 nonce: str | None = None) -> dict[str, Any]:
    """A signed request document, issued at ``now`` (unix s)."""
    doc: dict[str, Any] = {
        "schema": COMMAND_SCHEMA, "command": command, "args": dict(args), "issued_at": now,
        "nonce": nonce or secrets.token_hex(16), "operator": operator,
    }
    doc["mac"] = mac_of(doc, key)
    return doc


# --- the pure core ---------------------------------------------------------------------

@dataclass(frozen=True)
class OperatorCommand:
    """An authenticated command, for the control thread to apply."""

    command: str  # one of COMMANDS
    operator: str
    nonce: str
    issued_at: float  # unix s
    target: tuple[float, float] | None = None  # set-target: (x east, y north) local m


@dataclass(frozen=True)
class Verdict:
    """The outcome of authenticating one request."""

    accepted: bool
    reason: str
    operator: str  # as claimed; "?" when unreadable (not authenticated when refused)
    command: str  # as claimed; "?" when unreadable
    item: OperatorCommand | None = None


def _claimed(doc: Any, name: str) -> str:
    """A claimed field, made safe for a log line (printable, at most 64 chars)."""
    v = doc.get(name) if isinstance(doc, dict) else None
    if not isinstance(v, str) or not v:
        return "?"
    return "".join(c if c.isprintable() and not c.isspace() else "_" for c in v[:64])


def _first_error(e: ValidationError) -> str:
    err = e.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "payload"
    return f"{where}: {err['msg']}"


@dataclass
class Authenticator:
    """Checks requests: mac, freshness (±``fresh_s``), nonce replay (a bounded cache).

    Pure: takes the payload and ``now`` (unix s); no clock, no I/O. Nonces are remembered
    only for requests that verified, so an outsider cannot fill the cache; when it is
    full the oldest is forgotten and anything issued at or before it is refused as stale.
    """

    key: bytes | None
    fresh_s: float = FRESH_S
    cache_size: int = REPLAY_CACHE
    _seen: OrderedDict[str, float] = field(default_factory=OrderedDict)
    _floor: float = -math.inf

    def check(self, payload: bytes, now: float) -> Verdict:
        try:
            doc = json.loads(payload.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            return Verdict(False, "malformed: not UTF-8 JSON", "?", "?")
        op, cmd = _claimed(doc, "operator"), _claimed(doc, "command")
        refuse = lambda reason: Verdict(False, reason, op, cmd)  # noqa: E731
        if not isinstance(doc, dict):
            return refuse("malformed: not a JSON object")
        if self.key is None:
            return refuse("no swarm key configured: operator commands are disabled")
        mac = doc.get("mac")
        if not isinstance(mac, str) or not mac:
            return refuse("unsigned: no mac")
        try:
            expected = mac_of(doc, self.key)
        except ValueError:  # NaN or Infinity: JSON has no canonical form for them
            return refuse("malformed: a number is NaN or infinite")
        if not hmac.compare_digest(mac.encode("utf-8"), expected.encode("ascii")):
            return refuse("bad mac: not signed with this swarm's key")
        return self._validated(doc, now, refuse)

    def _validated(self, doc: dict[str, Any], now: float, refuse: Callable[[str], Verdict]) -> Verdict:
        try:
            req = CommandRequest.model_validate(doc)
            target = self._args(req)
        except ValidationError as e:
            return refuse(f"malformed: {_first_error(e)}")
        age_s = now - req.issued_at
        if abs(age_s) > self.fresh_s:
            return refuse(f"stale: issued {age_s:.1f} s before now, allowed ±{self.fresh_s:g} s")
        if req.issued_at <= self._floor:
            return refuse("stale: older than the replay cache remembers")
        if req.nonce in self._seen:
            return refuse("replayed: nonce already used")
        self._remember(req.nonce, req.issued_at, now)
        item = OperatorCommand(req.command, req.operator, req.nonce, req.issued_at, target)
        return Verdict(True, "authenticated", req.operator, req.command, item)

    @staticmethod
    def _args(req: CommandRequest) -> tuple[float, float] | None:
        if req.command == "set-target":
            a = SetTargetArgs.model_validate(req.args)
            return (a.x, a.y)
        NoArgs.model_validate(req.args)
        return None

    def _remember(self, nonce: str, issued_at: float, now: float) -> None:
        for old, t in list(self._seen.items()):  # drop what is stale anyway (oldest first)
            if t >= now - self.fresh_s:
                break
            del self._seen[old]
        self._seen[nonce] = issued_at
        while len(self._seen) > self.cache_size:
            _, t = self._seen.popitem(last=False)
            self._floor = max(self._floor, t)


# --- the zenoh adapter -----------------------------------------------------------------

Handler = Callable[[OperatorCommand], tuple[bool, str]]


def command_key(swarm: str) -> str:
    """The queryable's key expression for ``swarm``."""
    return f"antijam/{swarm}/command"


class CommandLog:
    """Every request, one line on stderr and one JSON line appended to ``path`` (if given).
    Entries hold the claimed operator and command, the outcome and its reason; never the
    key or the mac."""

    def __init__(self, path: str | None, stream: Any = None) -> None:
        self._stream = stream
        self._lock = threading.Lock()
        self._file = None
        self._failed = False
        if path:
            try:
                self._file = open(path, "a", encoding="utf-8")  # noqa: SIM115 - held for the channel's life
            except OSError as e:
                raise OperatorError(f"command log {path}: {e.strerror or e}") from None

    def write(self, entry: dict[str, Any]) -> None:
        what = f"{entry['command']} by {entry['operator']}"
        verdict = "accepted" if entry["accepted"] else "refused"
        line = f"antijam operator: {what}: {verdict}: {entry['reason']}"
        with self._lock:
            print(line, file=self._stream or sys.stderr, flush=True)
            if self._file is None or self._failed:
                return
            try:
                self._file.write(json.dumps(entry, separators=(",", ":")) + "\n")
                self._file.flush()
            except (OSError, ValueError) as e:  # a full disk must not stop the GCS; say it once
                self._failed = True
                print(f"antijam operator: command log: {e}; logging to stderr only", file=self._stream or sys.stderr)

    def close(self) -> None:
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


class OperatorChannel:
    """The GCS's side: a queryable on ``antijam/<swarm>/command``.

    The zenoh callback (zenoh's thread) only authenticates, logs refusals, answers them
    and queues accepted commands with their query. ``poll()`` (the control thread, each
    step; never blocks) runs ``handler`` on each queued command and answers with what
    it returned, ``(accepted, reason)``. ``key`` None refuses every command.
    """

    def __init__(self, session: Any, swarm: str, key: bytes | None, handler: Handler,
                 log_path: str | None = None, *, clock: Callable[[], float] = time.time,
                 fresh_s: float = FRESH_S, log_stream: Any = None) -> None:
        import zenoh

        self._zenoh = zenoh
        self.swarm = swarm
        self.key_expr = command_key(swarm)
        self._handler = handler
        self._clock = clock
        self._auth = Authenticator(key, fresh_s)
        self._auth_lock = threading.Lock()
        self._queue: queue.Queue[tuple[OperatorCommand, Any]] = queue.Queue(maxsize=QUEUE_SIZE)
        self._log = CommandLog(log_path, log_stream)
        self.accepted = 0
        self.refused = 0
        self._closed = False
        self._queryable = session.declare_queryable(self.key_expr, self._on_query)

    # --- zenoh's thread ------------------------------------------------------------
    def _on_query(self, query: Any) -> None:
        try:
            if str(query.key_expr) != self.key_expr:
                return  # a wildcard get (antijam watch's fill-in) is not a command
            payload = query.payload.to_bytes() if query.payload is not None else b""
            if not payload:
                verdict = Verdict(False, "malformed: empty payload", "?", "?")
            elif len(payload) > MAX_PAYLOAD_BYTES:
                verdict = Verdict(False, f"malformed: payload over {MAX_PAYLOAD_BYTES} bytes", "?", "?")
            else:
                with self._auth_lock:
                    verdict = self._auth.check(payload, self._clock())
            self._route(verdict, query)
        except Exception as e:  # noqa: BLE001 - zenoh's callback thread must survive anything
            print(f"antijam operator: query {self.key_expr}: {type(e).__name__}: {e}", file=sys.stderr)

    def _route(self, verdict: Verdict, query: Any) -> None:
        if verdict.item is None:
            self._finish(verdict, query, False, verdict.reason)
        elif self._closed:
            self._finish(verdict, query, False, "GCS shutting down")
        else:
            try:
                self._queue.put_nowait((verdict.item, query))
            except queue.Full:
                self._finish(verdict, query, False, f"busy: {QUEUE_SIZE} commands waiting")

    # --- the control thread ----------------------------------------------------------
    def poll(self) -> list[OperatorCommand]:
        """Apply every queued command (``handler``), answer each; returns those handled."""
        done: list[OperatorCommand] = []
        while True:
            try:
                item, query = self._queue.get_nowait()
            except queue.Empty:
                return done
            try:
                accepted, reason = self._handler(item)
            except Exception as e:  # noqa: BLE001 - a bad command must not stop the loop
                accepted, reason = False, f"GCS error applying it: {type(e).__name__}"
            verdict = Verdict(True, "authenticated", item.operator, item.command, item)
            self._finish(verdict, query, bool(accepted), str(reason))
            done.append(item)

    def _finish(self, verdict: Verdict, query: Any, accepted: bool, reason: str) -> None:
        """Log the outcome and answer the query."""
        now = self._clock()
        with self._auth_lock:  # _finish runs on zenoh's threads and on the control thread
            if accepted:
                self.accepted += 1
            else:
                self.refused += 1
        entry: dict[str, Any] = {
            "t": now, "swarm": self.swarm, "command": verdict.command, "operator": verdict.operator,
            "authenticated": verdict.item is not None, "accepted": accepted, "reason": reason,
        }
        if verdict.item is not None:
            entry["nonce"] = verdict.item.nonce
            entry["issued_at"] = verdict.item.issued_at
            if verdict.item.target is not None:
                entry["target"] = list(verdict.item.target)
        self._log.write(entry)
        reply = CommandReply(accepted=accepted, reason=reason, t=now)
        try:
            query.reply(self.key_expr, reply.to_json(), encoding=self._zenoh.Encoding.APPLICATION_JSON)
            query.drop()
        except self._zenoh.ZError as e:  # the querier gave up meanwhile: logged above already
            print(f"antijam operator: reply to {verdict.operator}: {e}", file=sys.stderr)

    def close(self) -> None:
        """Stop serving; commands still queued are refused."""
        if self._closed:
            return
        self._closed = True
        self._queryable.undeclare()
        while True:
            try:
                item, query = self._queue.get_nowait()
            except queue.Empty:
                break
            verdict = Verdict(True, "authenticated", item.operator, item.command, item)
            self._finish(verdict, query, False, "GCS shutting down")
        self._log.close()


# --- the operator's side ---------------------------------------------------------------

def check_args(command: str, args: Mapping[str, Any]) -> dict[str, Any]:
    """The arguments ``command`` takes, validated (``OperatorError`` names the field)."""
    if command not in COMMANDS:
        raise OperatorError(f"command {command!r}: must be one of {', '.join(COMMANDS)}")
    model = SetTargetArgs if command == "set-target" else NoArgs
    try:
        return model.model_validate(dict(args)).model_dump()
    except ValidationError as e:
        raise OperatorError(f"{command} args: {_first_error(e)}") from None


def check_operator(name: str) -> str:
    """An operator name as the GCS accepts it: 1-64 of letters, digits and ``_ . @ -``."""
    try:
        _OperatorName.model_validate({"operator": name})
    except ValidationError as e:
        raise OperatorError(f"operator name {name[:64]!r}: {_first_error(e)}") from None
    return name


class _OperatorName(BaseModel):
    operator: str = Field(min_length=1, max_length=64, pattern=OPERATOR_PATTERN)


def send_command(session: Any, swarm: str, command: str, args: Mapping[str, Any], key: bytes,
                 operator: str, timeout_s: float = 5.0) -> dict[str, Any]:
    """Sign and send one command; return the GCS's reply (a ``CommandReply`` document).

    Sent again, freshly signed, only while no GCS serves the key (the get came back
    empty at once, e.g. before the session's connection was up). ``OperatorError`` when
    nothing answered within ``timeout_s``.
    """
    import zenoh

    args = check_args(command, args)
    check_operator(operator)
    key_expr = command_key(swarm)
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        doc = make_request(command, args, key, operator, time.time())
        started = time.monotonic()
        for r in session.get(key_expr, payload=json.dumps(doc), encoding=zenoh.Encoding.APPLICATION_JSON, timeout=left):
            if r.ok is None:
                raise OperatorError(f"{key_expr}: error reply: {r.err.payload.to_string()[:200]}")
            try:
                return CommandReply.model_validate_json(r.ok.payload.to_bytes()).model_dump(by_alias=True)
            except ValidationError as e:
                raise OperatorError(f"{key_expr}: not a command reply: {_first_error(e)}") from None
        if time.monotonic() - started >= left - 0.05:
            raise OperatorError(f"{key_expr}: the GCS did not answer within {timeout_s:g} s")
        time.sleep(min(0.1, max(deadline - time.monotonic(), 0)))
    raise OperatorError(f"{key_expr}: no GCS serves it (nothing answered within {timeout_s:g} s)")
