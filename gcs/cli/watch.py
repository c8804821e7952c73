"""``antijam watch``: a live view of what the GCS publishes over zenoh.

Connects (peer mode, to ``tcp/127.0.0.1:7447`` unless told otherwise), subscribes to
``antijam/<swarm>/**``, asks the GCS's queryable for the latest of every key (on
start and whenever the GCS comes back), and follows the liveliness tokens for
presence. It may start before the GCS and survives the GCS restarting: zenoh retries
the connection. ``--json`` prints one JSON object per message instead of the view:

    {"key": ..., "via": "sub" | "get", "payload": {...}}
    {"key": ".../alive/vehicle/3", "via": "liveliness", "alive": true}

A payload that does not validate is reported on stderr (one line naming the key and
the reason) and the watch goes on.
"""
from __future__ import annotations

import argparse
import json
import queue
import shutil
import signal
import sys
import time
from typing import Any

import zenoh

from gcs.cli import CliError
from gcs.edge.fanout import DEFAULT_CONNECT, FanoutError, Keys, check_swarm, open_session, session_config
from gcs.edge.payloads import PayloadError, parse_payload, to_document
from gcs.view.watch_state import WatchState, render

REDRAW_S = 0.25
_CLEAR = "\x1b[H\x1b[2J"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", default="default", help="swarm name in the keys (default: default)")
    parser.add_argument("--connect", default=DEFAULT_CONNECT, help=f"zenoh endpoint of the GCS (default {DEFAULT_CONNECT})")
    parser.add_argument("--config", metavar="FILE", help="zenoh json5 config file (replaces --connect)")
    parser.add_argument("--json", action="store_true", help="one JSON object per message on stdout, for scripts")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S", help="exit after S seconds (default: run until interrupted)")


class _Inbox:
    """Zenoh callbacks (on zenoh's threads) only enqueue; the main loop does the rest."""

    def __init__(self) -> None:
        self.q: queue.Queue[tuple[str, str, Any]] = queue.Queue(maxsize=100_000)

    def _put(self, item: tuple[str, str, Any]) -> None:
        try:
            self.q.put_nowait(item)
        except queue.Full:
            pass  # a stalled terminal must not grow memory without bound

    def sample(self, s: zenoh.Sample) -> None:
        self._put(("sub", str(s.key_expr), s.payload.to_bytes()))

    def reply(self, r: zenoh.Reply) -> None:
        if r.ok is not None:
            self._put(("get", str(r.ok.key_expr), r.ok.payload.to_bytes()))

    def liveliness(self, s: zenoh.Sample) -> None:
        self._put(("liveliness", str(s.key_expr), s.kind == zenoh.SampleKind.PUT))


class _Watcher:
    def __init__(self, args: argparse.Namespace, keys: Keys) -> None:
        self.args, self.keys = args, keys
        self.state = WatchState(swarm=keys.swarm)
        self.inbox = _Inbox()
        conf = session_config(args.config, connect=None if args.config else args.connect)
        self.session = open_session(conf, f"watch, connect {args.config or args.connect}")
        self.session.declare_subscriber(keys.all, self.inbox.sample)
        self.session.liveliness().declare_subscriber(keys.alive, self.inbox.liveliness, history=True)
        self.fill_in()

    def fill_in(self) -> None:
        """Ask the GCS's queryable for the latest of every key (answers arrive in the inbox)."""
        self.session.get(self.keys.all, self.inbox.reply, timeout=5.0)

    def handle(self, via: str, key: str, value: Any, now: float) -> None:
        """One inbox item: update the state, print it with --json."""
        if via == "liveliness":
            who = key[len(self.keys.root) + len("/alive/"):]
            if who == "gcs" and value and not self.state.gcs_alive:
                self.fill_in()  # the GCS (re)started: get everything it has at once
            self.state.presence(who, bool(value))
            self._emit({"key": key, "via": via, "alive": bool(value)})
            return
        try:
            payload = parse_payload(key, value)
        except PayloadError as e:
            print(f"antijam watch: {e}", file=sys.stderr, flush=True)
            return
        self.state.apply(payload, now)
        self._emit({"key": key, "via": via, "payload": to_document(payload)})

    def _emit(self, doc: dict) -> None:
        if self.args.json:
            sys.stdout.write(json.dumps(doc, separators=(",", ":")) + "\n")
            sys.stdout.flush()

    def loop(self) -> None:
        deadline = time.monotonic() + self.args.duration if self.args.duration > 0 else float("inf")
        next_draw = 0.0
        while (now := time.monotonic()) < deadline:
            try:
                via, key, value = self.inbox.q.get(timeout=min(REDRAW_S, max(deadline - now, 0.001)))
                self.handle(via, key, value, now)
            except queue.Empty:
                pass
            if not self.args.json and now >= next_draw:  # at most 4 redraws a second
                size = shutil.get_terminal_size((80, 24))
                sys.stdout.write(_CLEAR + render(self.state, now, size.columns, size.lines) + "\n")
                sys.stdout.flush()
                next_draw = now + REDRAW_S

    def close(self) -> None:
        self.session.close()


def run(args: argparse.Namespace) -> int:
    # SIGINT ends a watcher (Ctrl-C; a supervisor's stop) even where it was started with SIGINT ignored, as
    # POSIX shells start background jobs (`cmd &` in a script): Python then installs no KeyboardInterrupt,
    # and such a watcher ran on until it was killed (the suite, run from a background job, failed so)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    if args.duration < 0:
        raise CliError(f"--duration: must be >= 0 seconds, got {args.duration}")
    try:
        keys = Keys(check_swarm(args.swarm))
        watcher = _Watcher(args, keys)
    except FanoutError as e:
        raise CliError(str(e)) from None
    try:
        watcher.loop()
    except (KeyboardInterrupt, BrokenPipeError):
        pass
    finally:
        watcher.close()
    return 0
