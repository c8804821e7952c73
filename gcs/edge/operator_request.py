"""An operator command as it travels: its wire documents, its signature, and the check a GCS makes of it.

A command is one JSON object (``CommandRequest``)::

    {"schema": "antijam/command/2", "command": "set-target", "args": {"x": 250.0, "y": 10.0},
     "swarm": "default", "issued_at": 1718000000.25, "nonce": "3f9c...", "operator": "alice",
     "mac": "<hex>"}

``mac`` is HMAC-SHA256, with the operator key, over the canonical JSON of every other
field (``canonical_json``: keys sorted, no spaces, ASCII). A request is refused unless
its mac verifies, it names this GCS's swarm (the mac covers it: a command does not
replay into another swarm that shares the key), ``issued_at`` (unix seconds) is within
``FRESH_S`` of the GCS's clock and after the GCS started, and its nonce was not seen
before. The nonce cache lives in memory; a request issued before this GCS started is
refused, so a restart opens no replay window (an operator whose clock lags the GCS's
by d seconds waits d seconds after a restart).

The operator key is not the MAVLink signing key: it is derived from it (HKDF-SHA256,
``operator_key``, label ``OPERATOR_KEY_INFO``), so the two uses never share a key. That
separates uses, not holders: whoever holds the swarm key can derive it. To keep
vehicles that hold the signing key from commanding the swarm, give the operators and
the GCS a root of their own (``gcs.edge.keys.load_operator_key``: ``$ANTIJAM_OPERATOR_KEY``).

Every reply (``CommandReply``) names the GCS part that sent it, echoes the request's
nonce and carries a mac with the same key: ``check_reply`` refuses one that any other
zenoh participant made up, or one that answers another request.

Rules for this module: pure. ``Authenticator`` takes bytes and ``now`` and returns a
``Verdict``; nothing here reads a clock, a file or a network, so the check is tested
without zenoh. The queryable that feeds it is ``gcs.edge.operator_channel``.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import math
import secrets
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

COMMAND_SCHEMA = "antijam/command/2"
REPLY_SCHEMA = "antijam/command-reply/2"
OPERATOR_KEY_INFO = b"antijam operator command v2"  # HKDF label of the operator key
FRESH_S = 30.0  # issued_at may differ from the GCS's clock by this much (s)
REPLAY_CACHE = 4096  # nonces remembered; older ones are refused as stale instead
Command = Literal["set-target", "hold", "resume", "abort"]
COMMANDS: tuple[str, ...] = ("set-target", "hold", "resume", "abort")
OPERATOR_PATTERN = r"^[A-Za-z0-9_.@\-]+$"


class OperatorError(ValueError):
    """Bad arguments, answer or command log; one line that never holds the key."""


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
    schema_: Literal["antijam/command/2"] = Field(alias="schema")
    command: Command
    swarm: str = Field(min_length=1, max_length=64, description="the swarm it is meant for")
    args: dict[str, Any] = Field(default_factory=dict, description="per command: set-target {x, y} (m); others {}")
    issued_at: float = Field(allow_inf_nan=False, description="unix time the operator signed it (s)")
    nonce: str = Field(min_length=8, max_length=128, pattern=r"^[A-Za-z0-9_\-]+$")
    operator: str = Field(min_length=1, max_length=64, pattern=OPERATOR_PATTERN)
    mac: str = Field(pattern=r"^[0-9a-f]{64}$", description="HMAC-SHA256 hex of the canonical JSON")


class CommandReply(BaseModel):
    """The GCS's answer to one request; ``mac`` covers every other field (as a request's)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    schema_: Literal["antijam/command-reply/2"] = Field(REPLY_SCHEMA, alias="schema")
    accepted: bool
    reason: str
    t: float = Field(description="unix time of the answer (s)")
    part: str = Field(max_length=64, description="the GCS part that answered (its zenoh id)")
    nonce: str = Field(max_length=128, description="the nonce of the request it answers")
    mac: str = Field("", description="HMAC-SHA256 hex with the operator key; empty: the GCS has no key")

    def to_json(self) -> bytes:
        return self.model_dump_json(by_alias=True).encode("utf-8")


def canonical_json(doc: Mapping[str, Any]) -> bytes:
    """The bytes the mac covers: ``doc`` without ``mac``, keys sorted, compact, ASCII."""
    body = {k: v for k, v in doc.items() if k != "mac"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode("ascii")


def mac_of(doc: Mapping[str, Any], key: bytes) -> str:
    """HMAC-SHA256 (hex) of ``canonical_json(doc)`` with ``key``."""
    return hmac.new(key, canonical_json(doc), hashlib.sha256).hexdigest()


def operator_key(root: bytes) -> bytes:
    """The 32-byte operator key of a root key (the swarm key, or an operator root): HKDF-SHA256
    (RFC 5869) with salt ``b"antijam"`` and info ``OPERATOR_KEY_INFO``."""
    prk = hmac.new(b"antijam", root, hashlib.sha256).digest()
    return hmac.new(prk, OPERATOR_KEY_INFO + b"\x01", hashlib.sha256).digest()


def make_request(command: str, args: Mapping[str, Any], key: bytes, operator: str, now: float,
                 nonce: str | None = None, swarm: str = "default") -> dict[str, Any]:
    """A request document for ``swarm``, issued at ``now`` (unix s), signed with the operator
    key of the root ``key``."""
    doc: dict[str, Any] = {
        "schema": COMMAND_SCHEMA, "command": command, "args": dict(args), "swarm": swarm, "issued_at": now,
        "nonce": nonce or secrets.token_hex(16), "operator": operator,
    }
    doc["mac"] = mac_of(doc, operator_key(key))
    return doc


def make_reply(accepted: bool, reason: str, now: float, part: str, nonce: str, key: bytes | None) -> CommandReply:
    """A reply, signed with the operator key of the root ``key`` (unsigned when there is none)."""
    doc = {"schema": REPLY_SCHEMA, "accepted": accepted, "reason": reason, "t": now, "part": part[:64], "nonce": nonce[:128]}
    return CommandReply.model_validate({**doc, "mac": mac_of(doc, operator_key(key)) if key is not None else ""})


def check_reply(data: bytes, key: bytes, nonce: str) -> dict[str, Any]:
    """A reply document that a GCS holding ``key`` made for the request ``nonce``; ``OperatorError`` otherwise."""
    try:
        reply = CommandReply.model_validate_json(data)
    except ValidationError as e:
        raise OperatorError(f"not a command reply: {first_error(e)}") from None
    doc = reply.model_dump(by_alias=True)
    if not reply.mac or not hmac.compare_digest(reply.mac, mac_of(doc, operator_key(key))):
        raise OperatorError(f"reply from part {reply.part[:64]!r} is not signed with the swarm's operator key")
    if reply.nonce != nonce:
        raise OperatorError(f"reply from part {reply.part[:64]!r} answers another request")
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
    nonce: str = ""  # as claimed, for the reply to echo


def _claimed(doc: Any, name: str) -> str:
    """A claimed field, made safe for a log line (printable, at most 64 chars)."""
    v = doc.get(name) if isinstance(doc, dict) else None
    if not isinstance(v, str) or not v:
        return "?"
    return "".join(c if c.isprintable() and not c.isspace() else "_" for c in v[:64])


def first_error(e: ValidationError) -> str:
    """The first thing pydantic found wrong, as ``field: message`` for a one-line refusal."""
    err = e.errors()[0]
    where = ".".join(str(p) for p in err["loc"]) or "payload"
    return f"{where}: {err['msg']}"


@dataclass
class Authenticator:
    """Checks requests: mac, swarm, freshness (±``fresh_s``, after ``started_at``), nonce
    replay (a bounded cache).

    Pure: takes the payload and ``now`` (unix s); no clock, no I/O. ``key`` is the root
    key (the operator key is derived from it). Nonces are remembered only for requests
    that verified, so an outsider cannot fill the cache; when it is full the oldest is
    forgotten and anything issued at or before it is refused as stale. Anything issued at
    or before ``started_at`` (the GCS's start: the cache is empty then) is refused too.
    """

    key: bytes | None
    fresh_s: float = FRESH_S
    cache_size: int = REPLAY_CACHE
    swarm: str = "default"
    started_at: float = -math.inf
    _seen: OrderedDict[str, float] = field(default_factory=OrderedDict)
    _floor: float = -math.inf
    _op_key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self._floor = self.started_at
        self._op_key = operator_key(self.key) if self.key is not None else None

    def check(self, payload: bytes, now: float) -> Verdict:
        try:
            doc = json.loads(payload.decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            return Verdict(False, "malformed: not UTF-8 JSON", "?", "?")
        except RecursionError:
            return Verdict(False, "malformed: JSON nested too deep", "?", "?")
        op, cmd = _claimed(doc, "operator"), _claimed(doc, "command")
        nonce = doc.get("nonce") if isinstance(doc, dict) and isinstance(doc.get("nonce"), str) else ""
        nonce = nonce[:128]
        refuse = lambda reason: Verdict(False, reason, op, cmd, nonce=nonce)  # noqa: E731
        if not isinstance(doc, dict):
            return refuse("malformed: not a JSON object")
        if self._op_key is None:
            return refuse("no swarm key configured: operator commands are disabled")
        mac = doc.get("mac")
        if not isinstance(mac, str) or not mac:
            return refuse("unsigned: no mac")
        try:
            expected = mac_of(doc, self._op_key)
        except ValueError:  # NaN or Infinity: JSON has no canonical form for them
            return refuse("malformed: a number is NaN or infinite")
        except RecursionError:
            return refuse("malformed: JSON nested too deep")
        if not hmac.compare_digest(mac.encode("utf-8"), expected.encode("ascii")):
            return refuse("bad mac: not signed with this swarm's key")
        return self._validated(doc, now, refuse)

    def _validated(self, doc: dict[str, Any], now: float, refuse: Callable[[str], Verdict]) -> Verdict:
        try:
            req = CommandRequest.model_validate(doc)
            target = self._args(req)
        except ValidationError as e:
            return refuse(f"malformed: {first_error(e)}")
        if req.swarm != self.swarm:
            return refuse(f"wrong swarm: signed for {_claimed(doc, 'swarm')!r}, this is {self.swarm!r}")
        age_s = now - req.issued_at
        if abs(age_s) > self.fresh_s:
            return refuse(f"stale: issued {age_s:.1f} s before now, allowed ±{self.fresh_s:g} s")
        if req.issued_at <= self._floor:
            return refuse("stale: issued before this GCS started, or older than the replay cache remembers")
        if req.nonce in self._seen:
            return refuse("replayed: nonce already used")
        self._remember(req.nonce, req.issued_at, now)
        item = OperatorCommand(req.command, req.operator, req.nonce, req.issued_at, target)
        return Verdict(True, "authenticated", req.operator, req.command, item, req.nonce)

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


# --- the operator's side: what a command may say ------------------------------------

def check_args(command: str, args: Mapping[str, Any]) -> dict[str, Any]:
    """The arguments ``command`` takes, validated (``OperatorError`` names the field)."""
    if command not in COMMANDS:
        raise OperatorError(f"command {command!r}: must be one of {', '.join(COMMANDS)}")
    model = SetTargetArgs if command == "set-target" else NoArgs
    try:
        return model.model_validate(dict(args)).model_dump()
    except ValidationError as e:
        raise OperatorError(f"{command} args: {first_error(e)}") from None


def check_operator(name: str) -> str:
    """An operator name as the GCS accepts it: 1-64 of letters, digits and ``_ . @ -``."""
    try:
        _OperatorName.model_validate({"operator": name})
    except ValidationError as e:
        raise OperatorError(f"operator name {name[:64]!r}: {first_error(e)}") from None
    return name


class _OperatorName(BaseModel):
    operator: str = Field(min_length=1, max_length=64, pattern=OPERATOR_PATTERN)
