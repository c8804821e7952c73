"""Operator commands over zenoh: the GCS's queryable and the operator's sender.

A command is a zenoh query on ``antijam/<swarm>/command`` whose payload is one signed
JSON request (``gcs.edge.operator_request``: the documents, the mac, the freshness and
replay check). Every request gets one reply (``CommandReply``: signed, naming this
part by its zenoh id, echoing the request's nonce) and one log line (stderr, and a
JSON-lines file when configured) naming the command, the operator and the outcome;
neither ever holds the key. The operator's side (``send_to_parts``) waits for every
part's reply and keeps only authenticated ones: with two GCS parts, one may hold and
the other refuse, and the operator sees both.

Split so that the control loop never waits on zenoh: ``Authenticator`` is the pure core
(bytes and ``now`` in, a verdict out); ``OperatorChannel``'s zenoh callback only
authenticates and queues; ``OperatorChannel.poll`` (on the control thread) runs the
handler and replies then, from that thread (zenoh-python 1.x lets a ``Query`` be
answered later, from any thread, while the object is held).
"""
from __future__ import annotations

import json
import queue
import sys
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from gcs.edge.operator_request import (
    FRESH_S,
    Authenticator,
    OperatorCommand,
    OperatorError,
    Verdict,
    check_args,
    check_operator,
    check_reply,
    make_reply,
    make_request,
)

MAX_PAYLOAD_BYTES = 4096
QUEUE_SIZE = 64  # authenticated commands waiting for the control thread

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
        self._key = key
        self.part = str(session.zid()) if hasattr(session, "zid") else "gcs"
        self._auth = Authenticator(key, fresh_s, swarm=swarm, started_at=clock())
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
            verdict = Verdict(True, "authenticated", item.operator, item.command, item, item.nonce)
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
        reply = make_reply(accepted, reason, now, self.part, verdict.nonce, self._key)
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
            verdict = Verdict(True, "authenticated", item.operator, item.command, item, item.nonce)
            self._finish(verdict, query, False, "GCS shutting down")
        self._log.close()


def send_to_parts(session: Any, swarm: str, command: str, args: Mapping[str, Any], key: bytes,
                  operator: str, timeout_s: float = 5.0) -> list[dict[str, Any]]:
    """Sign and send one command; return every GCS part's authenticated reply, by part.

    Waits until every queryable that got the query answered (or ``timeout_s``). A reply
    not signed with the operator key, or answering another request, is left out and said
    on stderr. Sent again, freshly signed, only while no GCS serves the key (the get came
    back empty at once). ``OperatorError`` when no part answered within ``timeout_s``, or
    none with the key.
    """
    import zenoh

    args = check_args(command, args)
    check_operator(operator)
    key_expr = command_key(swarm)
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        doc = make_request(command, args, key, operator, time.time(), swarm=swarm)
        started = time.monotonic()
        replies: dict[str, dict[str, Any]] = {}
        heard = 0
        # every part replies on the one key: zenoh's default consolidation would keep only one
        for r in session.get(key_expr, payload=json.dumps(doc), encoding=zenoh.Encoding.APPLICATION_JSON, timeout=left,
                             consolidation=zenoh.ConsolidationMode.NONE):
            if r.ok is None:
                print(f"antijam command: {key_expr}: error reply: {r.err.payload.to_string()[:200]}", file=sys.stderr)
                continue
            data, heard = r.ok.payload.to_bytes(), heard + 1
            try:
                reply = check_reply(data, key, doc["nonce"])
            except OperatorError as e:
                print(f"antijam command: {key_expr}: {e}; ignored (it said: {_said(data)})", file=sys.stderr)
                continue
            replies.setdefault(reply["part"], reply)
        if replies:
            return [replies[p] for p in sorted(replies)]
        if heard:
            raise OperatorError(f"{key_expr}: no reply signed with this key ({heard} unauthenticated)")
        if time.monotonic() - started >= left - 0.05:
            raise OperatorError(f"{key_expr}: the GCS did not answer within {timeout_s:g} s")
        time.sleep(min(0.1, max(deadline - time.monotonic(), 0)))
    raise OperatorError(f"{key_expr}: no GCS serves it (nothing answered within {timeout_s:g} s)")


def _said(data: bytes) -> str:
    """What an unauthenticated reply claims, one short printable line."""
    try:
        doc = json.loads(data)
        text = f"{'accepted' if doc.get('accepted') else 'refused'}: {doc.get('reason')}"
    except (ValueError, AttributeError, RecursionError):
        text = "not JSON"
    return "".join(c if c.isprintable() else "_" for c in text[:200])


def send_command(session: Any, swarm: str, command: str, args: Mapping[str, Any], key: bytes,
                 operator: str, timeout_s: float = 5.0) -> dict[str, Any]:
    """``send_to_parts``, summed up as one reply: accepted when every part accepted, the
    reasons joined by part when several answered."""
    replies = send_to_parts(session, swarm, command, args, key, operator, timeout_s)
    if len(replies) == 1:
        return replies[0]
    return {**replies[0], "accepted": all(r["accepted"] for r in replies), "part": ",".join(r["part"] for r in replies),
            "reason": "; ".join(f"part {r['part']}: {'accepted' if r['accepted'] else 'refused'}: {r['reason']}"
                                for r in replies)}
