"""An operator command as it travels: its wire documents, its signature, and the check a GCS makes of it.

A command is one JSON object (``CommandRequest``)::

    {"schema": "antijam/command/1", "command": "set-target", "args": {"x": 250.0, "y": 10.0},
     "issued_at": 1718000000.25, "nonce": "3f9c...", "operator": "alice", "mac": "<hex>"}

``mac`` is HMAC-SHA256, with the swarm's key, over the canonical JSON of every other
field (``canonical_json``: keys sorted, no spaces, ASCII). A request is refused unless
its mac verifies, ``issued_at`` (unix seconds) is within ``FRESH_S`` of the GCS's clock
and its nonce was not seen before.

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

COMMAND_SCHEMA = "antijam/command/1"
REPLY_SCHEMA = "antijam/command-reply/1"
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


def first_error(e: ValidationError) -> str:
    """The first thing pydantic found wrong, as ``field: message`` for a one-line refusal."""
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
            return refuse(f"malformed: {first_error(e)}")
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
