"""Zenoh fan-out of what the GCS knows (DESIGN: "Zenoh keys"), as a ``gcs.edge.sink.Sink``.

The control thread only stores the latest value per key (a dict whose size is the
number of keys, so it is bounded) and sets an event; it never touches zenoh, never
encodes JSON, never waits on the network. A background thread encodes and puts each
key at most at its configured rate, keeps the latest document of every key for the
queryable on ``antijam/<swarm>/**`` (a late subscriber ``get``s everything at once),
and keeps the liveliness tokens (``alive/gcs``; ``alive/vehicle/<sysid>`` while the
vehicle's link is not lost) in step.

Embedded default: peer mode, listening on ``tcp/127.0.0.1:7447``, multicast scouting
off, so no router is needed on one machine; a zenoh json5 config file replaces all
of that (router, TLS, other endpoints).
"""
from __future__ import annotations

import json
import re
import sys
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh

from gcs.edge import payloads
from gcs.edge.sink import PlanReport, StatusReport, VehicleReport
from models.estimator.snapshot import Estimate

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
DEFAULT_CONNECT = DEFAULT_LISTEN
# A watcher started before the GCS, or across its restart, retries this often.
_RETRY = "{period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2}"


class FanoutError(RuntimeError):
    """Zenoh could not be set up (bad config file, endpoint in use); one line."""


@dataclass(frozen=True)
class Keys:
    """The key expressions of one swarm."""

    swarm: str = "default"

    @property
    def root(self) -> str:
        return f"antijam/{self.swarm}"

    @property
    def all(self) -> str:
        return f"{self.root}/**"

    def telemetry(self, sysid: int) -> str:
        return f"{self.root}/vehicle/{sysid}/telemetry"

    def plan(self, sysid: int) -> str:
        return f"{self.root}/vehicle/{sysid}/plan"

    @property
    def estimate(self) -> str:
        return f"{self.root}/jammer/estimate"

    @property
    def status(self) -> str:
        return f"{self.root}/status"

    @property
    def alive(self) -> str:
        return f"{self.root}/alive/**"

    @property
    def alive_gcs(self) -> str:
        return f"{self.root}/alive/gcs"

    def alive_vehicle(self, sysid: int) -> str:
        return f"{self.root}/alive/vehicle/{sysid}"


def _one_line(e: Exception) -> str:
    """zenoh's message without its Rust source location, on one line."""
    text = re.sub(r" at /\S+:\d+\.?", "", str(e))
    return " ".join(text.split())


def check_swarm(swarm: str) -> str:
    """A swarm name must be one zenoh key chunk: no ``/``, ``*``, ``$``, ``?``, ``#``, not empty."""
    if not swarm or any(c in swarm for c in "/*$?#") or swarm != swarm.strip():
        raise FanoutError(f"swarm name {swarm!r}: must be one non-empty key chunk without / * $ ? #")
    return swarm


Endpoints = str | Sequence[str] | None


def _endpoints(e: Endpoints) -> list[str]:
    return [] if e is None else [e] if isinstance(e, str) else list(e)


def session_config(
    config_path: str | Path | None = None,
    *,
    listen: Endpoints = None,
    connect: Endpoints = None,
    mode: str = "peer",
    multicast_scouting: bool = False,
) -> zenoh.Config:
    """The zenoh config: the json5 file when given, else the embedded default built from
    ``mode`` ("peer" | "client"), the endpoints (zenoh locators such as
    ``tcp/127.0.0.1:7447``) and whether to scout by multicast."""
    if config_path is not None:
        try:
            return zenoh.Config.from_file(str(config_path))
        except zenoh.ZError as e:
            raise FanoutError(f"{config_path}: not a usable zenoh config: {_one_line(e)}") from None
    conf = zenoh.Config()
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast_scouting)))
        conf.insert_json5("listen/endpoints", json.dumps(_endpoints(listen)))
        conf.insert_json5("connect/endpoints", json.dumps(_endpoints(connect)))
        conf.insert_json5("connect/retry", _RETRY)
        conf.insert_json5("connect/exit_on_failure", "false")
    except zenoh.ZError as e:
        raise FanoutError(f"zenoh endpoints listen {listen!r} connect {connect!r}: {_one_line(e)}") from None
    return conf


def open_session(conf: zenoh.Config, what: str) -> zenoh.Session:
    """Open a session; a failure (endpoint in use, bad locator) is one ``FanoutError`` line."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise FanoutError(f"cannot open zenoh session ({what}): {_one_line(e)}") from None


@dataclass
class _Pending:
    kind: str  # "telemetry" | "plan" | "estimate" | "status"
    value: Any
    since: float  # monotonic time it was stored


class ZenohSink:
    """Publishes the GCS's observations over zenoh without ever blocking the caller.

    Rates are maxima per key (Hz): a key updated faster is published at that rate with
    its latest value; a key updated slower is published on every update. ``listen`` /
    ``connect`` take one zenoh locator or a list; ``config_path`` (a zenoh json5 file)
    replaces them, ``mode`` and ``multicast_scouting`` altogether.
    """

    def __init__(
        self,
        swarm: str = "default",
        config_path: str | Path | None = None,
        listen: Endpoints = DEFAULT_LISTEN,
        telemetry_hz: float = 5.0,
        estimate_hz: float = 2.0,
        plan_hz: float = 10.0,
        status_hz: float = 1.0,
        connect: Endpoints = None,
        mode: str = "peer",
        multicast_scouting: bool = False,
    ) -> None:
        self.keys = Keys(check_swarm(swarm))
        rates = {"telemetry": telemetry_hz, "estimate": estimate_hz, "plan": plan_hz, "status": status_hz}
        for name, hz in rates.items():
            if not hz > 0:
                raise FanoutError(f"{name}_hz: must be > 0, got {hz}")
        self._period_s = {k: 1.0 / v for k, v in rates.items()}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._pending: dict[str, _Pending] = {}
        self._last_put: dict[str, float] = {}
        self._latest: dict[str, bytes] = {}
        self._links: dict[int, str] = {}
        self._lost: set[int] = set()
        self._calls = 0
        self._call_ns_total = 0
        self._call_ns_max = 0
        self._published = 0
        self._errors = 0
        self._telemetry_puts: deque[float] = deque(maxlen=20_000)
        self._started = time.monotonic()
        conf = session_config(config_path, listen=listen, connect=connect, mode=mode, multicast_scouting=multicast_scouting)
        where = f"config {config_path}" if config_path else f"{mode}, listen {_endpoints(listen)}, connect {_endpoints(connect)}"
        self._session = open_session(conf, f"GCS, {where}")
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._tokens: dict[int, zenoh.LivelinessToken] = {}
        self._queryable = self._session.declare_queryable(self.keys.all, self._answer)
        self._gcs_token = self._session.liveliness().declare_token(self.keys.alive_gcs)
        self._thread = threading.Thread(target=self._run, name="zenoh-fanout", daemon=True)
        self._thread.start()

    # --- the control thread's side: store and return ---------------------------------

    def _store(self, key: str, kind: str, value: Any) -> None:
        t0 = time.perf_counter_ns()
        with self._lock:
            old = self._pending.get(key)
            self._pending[key] = _Pending(kind, value, old.since if old else time.monotonic())
        if old is None:
            self._wake.set()
        dt = time.perf_counter_ns() - t0
        self._calls += 1
        self._call_ns_total += dt
        if dt > self._call_ns_max:
            self._call_ns_max = dt

    def on_telemetry(self, report: VehicleReport) -> None:
        self._links[report.sysid] = report.link
        self._store(self.keys.telemetry(report.sysid), "telemetry", report)

    def on_estimate(self, t: float, estimate: Estimate) -> None:
        self._store(self.keys.estimate, "estimate", (t, estimate))

    def on_plan(self, plan: PlanReport) -> None:
        self._store(self.keys.plan(plan.sysid), "plan", plan)

    def on_status(self, status: StatusReport) -> None:
        self._lost = set(status.lost)
        self._store(self.keys.status, "status", status)

    def on_mavlink(self, raw: bytes, wall_time: float, outgoing: bool) -> None:
        """Frames go to the .tlog, not to zenoh."""

    # --- measurements ----------------------------------------------------------------

    def stats(self) -> payloads.FanoutStats:
        """Cost of the sink calls on the control thread, and the telemetry rate achieved."""
        now = time.monotonic()
        window_s = 5.0
        recent = sum(1 for t in list(self._telemetry_puts) if t > now - window_s)
        span = min(window_s, max(now - self._started, 1e-3))
        n = max(len(self._links), 1)
        calls = max(self._calls, 1)
        return payloads.FanoutStats(
            published=self._published,
            call_us_mean=self._call_ns_total / calls / 1e3,
            call_us_max=self._call_ns_max / 1e3,
            telemetry_hz=recent / span / n,
        )

    @property
    def session(self) -> zenoh.Session:
        """The sink's zenoh session, for other GCS parts to share (``gcs.edge.operator_channel.OperatorChannel``)."""
        return self._session

    @property
    def errors(self) -> int:
        """Values that could not be encoded (the first three reported on stderr)."""
        return self._errors

    # --- the background thread -------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.clear()  # before looking, so a store made meanwhile wakes the next wait
            try:
                wait_s = self._publish_due(time.monotonic())
                self._sync_tokens()
            except Exception as e:  # noqa: BLE001 - issue 13: a zenoh error must not end publishing
                self._errors += 1
                print(f"antijam fanout: {type(e).__name__}: {' '.join(str(e).split())[:200]}", file=sys.stderr)
                wait_s = 0.1
            self._wake.wait(wait_s)
        self._publish_due(float("inf"))

    def _publish_due(self, now: float) -> float:
        """Put every pending key whose period has elapsed; return seconds to the next one."""
        due: list[tuple[str, _Pending]] = []
        next_s = 0.5
        with self._lock:
            for key, item in list(self._pending.items()):
                ready_at = self._last_put.get(key, -1e18) + self._period_s[item.kind]
                if ready_at <= now:
                    due.append((key, self._pending.pop(key)))
                    self._last_put[key] = min(now, time.monotonic())
                else:
                    next_s = min(next_s, ready_at - now)
        for key, item in due:
            self._put(key, item)
        return max(next_s, 0.001)

    def _encode(self, item: _Pending) -> bytes:
        if item.kind == "telemetry":
            return payloads.telemetry_from(item.value).to_json()
        if item.kind == "plan":
            return payloads.plan_from(item.value).to_json()
        if item.kind == "estimate":
            return payloads.estimate_from(*item.value).to_json()
        return payloads.status_from(item.value, self.stats()).to_json()

    def _put(self, key: str, item: _Pending) -> None:
        try:
            data = self._encode(item)
        except (ValueError, TypeError) as e:  # pydantic's ValidationError is a ValueError
            self._errors += 1
            if self._errors <= 3:  # say it, but do not flood the GCS's stderr
                print(f"antijam fanout: {key}: cannot encode: {' '.join(str(e).split())[:300]}", file=sys.stderr)
            return
        with self._lock:
            self._latest[key] = data
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._session.declare_publisher(
                key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=zenoh.CongestionControl.DROP
            )
            self._publishers[key] = pub
        pub.put(data)
        self._published += 1
        if item.kind == "telemetry":
            self._telemetry_puts.append(time.monotonic())

    def _sync_tokens(self) -> None:
        """Declare a token for every vehicle whose link is up, undeclare the lost ones."""
        alive = {s for s, link in list(self._links.items()) if link != "lost" and s not in self._lost}
        for sysid in alive - self._tokens.keys():
            self._tokens[sysid] = self._session.liveliness().declare_token(self.keys.alive_vehicle(sysid))
        for sysid in set(self._tokens) - alive:
            self._tokens.pop(sysid).undeclare()

    def _answer(self, query: zenoh.Query) -> None:
        """Queryable: reply the latest document of every key the selector matches."""
        try:
            with self._lock:
                latest = list(self._latest.items())
            for key, data in latest:
                if zenoh.KeyExpr(key).intersects(query.key_expr):
                    query.reply(key, data, encoding=zenoh.Encoding.APPLICATION_JSON)
        except zenoh.ZError as e:  # a querier gone mid-reply must not hurt the GCS
            print(f"antijam fanout: query {query.selector}: {e}", file=sys.stderr)

    def close(self) -> None:
        """Publish what is pending, withdraw the tokens, close the session."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5.0)
        for token in self._tokens.values():
            token.undeclare()
        self._tokens.clear()
        self._gcs_token.undeclare()
        self._queryable.undeclare()
        self._session.close()

    def __enter__(self) -> "ZenohSink":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

