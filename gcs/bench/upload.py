"""Mission uploads and commands through a lossy relay, against the stub's vehicles.

The stub runs in its own process; the GCS side is the real ``gcs.edge.link.Link`` and the
real sans-IO machines (``gcs.protocol.mission_client.MissionUpload`` with timeouts from
``TransferTimeouts.from_link``, ``gcs.fleet.one_command.OneCommand`` with ``command_timeouts``), as
the GCS's uploader and flight sequence size them. ``drive`` runs any number of them at
once, each on its own link, in one loop (a vehicle each, so trials run side by side);
``Retrying`` tries a failed upload again after the uploader's back-off. The relay
(``gcs.bench.relay``) drops a share of datagrams each way.

``run_uploads`` is the ``antijam bench`` section: each row runs its uploads side by side
(one stub vehicle and one relay each, with the row's loss and one-way delay) and
compares their median with the ideal (items + 1) x RTT / (1 - loss)^2 (MISSION_COUNT,
then one request/item round trip per item, the ACK riding on the last one, each tried
until it got through both ways); RTT is the median COMMAND_LONG -> COMMAND_ACK round
trip through a clean relay with the same delay.
"""
from __future__ import annotations

import math
import selectors
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from gcs.bench.relay import LossyRelay
from gcs.bench.stubproc import stub
from gcs.fleet.autopilot import ARDUCOPTER
from gcs.fleet.one_command import OneCommand, command_timeouts
from gcs.edge.link import Link
from gcs.protocol.command import CommandAccepted
from gcs.protocol.mission_client import (
    ClearCompleted,
    DownloadCompleted,
    MissionUpload,
    SetCurrentCompleted,
    TransferTimeouts,
    UploadCompleted,
    UploadFailed,
)
from gcs.protocol.mission_types import DIALECT as M
from gcs.protocol.mission_types import MissionItem, waypoint
from gcs.protocol.rtt import RttEstimator
from gcs.fleet.uploader import upload_backoff_s
from models.world.geo import Home

# The final events that mean a machine succeeded.
SUCCESSES = (UploadCompleted, DownloadCompleted, ClearCompleted, SetCurrentCompleted, CommandAccepted)

HOME = Home(36.3725, 127.3604, 0.0)
STUB_UP_S = 30.0
HELLO_EVERY_S = 0.3
POLL_MAX_S = 0.02  # longest wait for input between timer checks (s)


def mission_items(n: int, variant: float = 0.0) -> list[MissionItem]:
    """``n`` items (item 0 = home); ``variant`` shifts the waypoints, so that missions of
    different trials differ and an older one cannot pass for a newer one."""
    out = [waypoint(0, HOME.lat, HOME.lon, 0.0)]
    for i in range(1, n):
        lat, lon = HOME.to_global(10.0 * i + variant, 5.0 * (i % 2) + 0.5 * variant)
        out.append(waypoint(i, lat, lon, 30.0))
    return out


@dataclass
class Outcome:
    """How one machine run by ``drive`` ended: its events and wall seconds taken."""

    events: list[Any] = field(default_factory=list)
    wall_s: float = 0.0
    done: bool = False

    @property
    def ok(self) -> bool:
        """Ended with a success event (a transfer completed, a command accepted)."""
        return bool(self.events) and isinstance(self.events[-1], SUCCESSES)


def drive(jobs: Sequence[tuple[Link, Any]], limit_s: float) -> list[Outcome]:
    """Run each (link, machine) until every machine is done or ``limit_s`` wall s pass.

    Machines have the protocol package's shape (``start``, ``handle_message``,
    ``handle_timer``, ``next_timer``, ``poll_events``; ``done``, or done at their first
    event, as ``gcs.fleet.one_command.OneCommand``); each sees only its own link's messages. Returns one ``Outcome`` per job, in order.
    """
    sel = selectors.DefaultSelector()
    t0 = time.monotonic()
    outs = [Outcome() for _ in jobs]
    for k, (link, machine) in enumerate(jobs):
        sel.register(link.fileno(), selectors.EVENT_READ, k)
        for msg in machine.start(t0):
            link.send(msg)
    try:
        while not all(o.done for o in outs) and time.monotonic() - t0 < limit_s:
            due = [t for (_, m), o in zip(jobs, outs) if not o.done and (t := m.next_timer()) is not None]
            wait = min([POLL_MAX_S] + [max(t - time.monotonic(), 0.0) for t in due])
            ready = {key.data for key, _ in sel.select(wait)}
            for k, ((link, machine), out) in enumerate(zip(jobs, outs)):
                if not out.done:
                    _step(link, machine, out, k in ready, t0)
                    if out.done:  # its link stays readable (telemetry): selecting it would spin this loop
                        sel.unregister(link.fileno())
    finally:
        sel.close()
    for (_, machine), out in zip(jobs, outs):
        out.events += machine.poll_events()
    return outs


def _step(link: Link, machine: Any, out: Outcome, readable: bool, t0: float) -> None:
    now = time.monotonic()
    for msg in link.read() if readable else []:
        for reply in machine.handle_message(msg, now):
            link.send(reply)
    due = machine.next_timer()
    if due is not None and time.monotonic() >= due:
        for msg in machine.handle_timer(time.monotonic()):
            link.send(msg)
    out.events += machine.poll_events()
    # Transfers say ``done``; a OneCommand only reports its final event.
    if getattr(machine, "done", bool(out.events)):
        out.done, out.wall_s = True, time.monotonic() - t0


class Retrying:
    """Uploads as ``gcs.fleet.uploader`` does: a failed transfer is started again after the
    uploader's back-off (``gcs.fleet.uploader.upload_backoff_s``), at
    most ``attempts`` transfers in all. Final event: the transfer's ``UploadCompleted``,
    or the last ``UploadFailed``. ``retries``: resends of all transfers plus re-attempts."""

    def __init__(self, make: Callable[[], MissionUpload], attempts: int) -> None:
        self.make, self.attempts = make, attempts
        self.current: MissionUpload | None = None
        self.started = 0
        self.finished_retries = 0
        self.resume_at: float | None = None
        self.done = False
        self._events: list[Any] = []

    @property
    def retries(self) -> int:
        running = self.current.retries if self.current is not None else 0
        return self.finished_retries + running + max(self.started - 1, 0)

    def start(self, now: float) -> list[Any]:
        self.current, self.started = self.make(), self.started + 1
        return self.current.start(now) + self._collect(now)

    def handle_message(self, msg: Any, now: float) -> list[Any]:
        if self.current is None:
            return []
        return self.current.handle_message(msg, now) + self._collect(now)

    def handle_timer(self, now: float) -> list[Any]:
        if self.resume_at is not None:
            if now < self.resume_at:
                return []
            self.resume_at = None
            return self.start(now)
        return [] if self.current is None else self.current.handle_timer(now) + self._collect(now)

    def next_timer(self) -> float | None:
        if self.done:
            return None
        return self.resume_at if self.resume_at is not None else self.current.next_timer() if self.current else None

    def poll_events(self) -> list[Any]:
        events, self._events = self._events, []
        return events

    def _collect(self, now: float) -> list[Any]:
        assert self.current is not None
        for ev in self.current.poll_events():
            if isinstance(ev, UploadFailed) and self.started < self.attempts:
                self.finished_retries += self.current.retries
                self.current = None
                self.resume_at = now + upload_backoff_s(self.started)
                return []
            if isinstance(ev, (UploadCompleted, UploadFailed)):
                self.done = True
                self._events.append(ev)
        return []


def set_mode(sysid: int, rtt_s: float, loss: float, mode: int = ARDUCOPTER.guided) -> OneCommand:
    """COMMAND_LONG MAV_CMD_DO_SET_MODE (custom ``mode``), timeouts as the GCS sizes them."""
    return OneCommand(sysid, 1, M.MAV_CMD_DO_SET_MODE, list(ARDUCOPTER.set_mode_params(mode)),
                      timeouts=command_timeouts(rtt_s, loss))


def hello(links: Sequence[Link], timeout_s: float = STUB_UP_S) -> list[bool]:
    """Say hello on every link until its vehicle streams to us (it answers whoever spoke
    last); True for each link that heard from it within ``timeout_s``."""
    heard = [False] * len(links)
    end, next_send = time.monotonic() + timeout_s, 0.0
    while not all(heard) and time.monotonic() < end:
        if time.monotonic() >= next_send:
            next_send = time.monotonic() + HELLO_EVERY_S
            for link, h in zip(links, heard):
                if not h:
                    link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4, 3))
        for k, link in enumerate(links):
            heard[k] = heard[k] or bool(link.read())
        time.sleep(0.002)
    return heard


def measure_rtt(link: Link, samples: int, target: int = 1) -> float:
    """Median COMMAND_LONG(REQUEST_MESSAGE) -> COMMAND_ACK round trip (s)."""
    out = []
    for _ in range(samples):
        t0 = time.perf_counter()
        link.send(M.MAVLink_command_long_message(target, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
        end = time.monotonic() + 1.0
        while time.monotonic() < end and not any(m.get_type() == "COMMAND_ACK" for m in link.read()):
            time.sleep(0.0005)
        if time.monotonic() < end:
            out.append(time.perf_counter() - t0)
    if not out:
        raise RuntimeError("the stub vehicle never acknowledged a command")
    return statistics.median(out)


@dataclass(frozen=True)
class Case:
    """One row of the upload benchmark: ``runs`` uploads of ``items`` side by side, each to
    its own stub vehicle through its own relay losing ``loss`` each way and holding every
    datagram ``delay_s`` one way; ``timers`` "rto" (paced by ``gcs.protocol.rtt``) or
    "fixed" (the spec's, ``TransferTimeouts.from_link``: the baseline)."""

    items: int
    loss: float
    delay_s: float = 0.0
    timers: str = "rto"


FULL_CASES = ([Case(10, 0.0), Case(100, 0.0)] + [Case(10, p) for p in (0.1, 0.3, 0.5, 0.7)]
              + [Case(10, 0.1, 0.05), Case(10, 0.1, 0.2), Case(10, 0.1, timers="fixed"), Case(10, 0.3, timers="fixed")])
CASES = {
    "full": (FULL_CASES, 20),
    "quick": ([Case(10, 0.0), Case(100, 0.0), Case(10, 0.1), Case(10, 0.3), Case(10, 0.1, 0.05),
               Case(10, 0.1, timers="fixed")], 10),
    "smoke": ([Case(10, 0.0), Case(100, 0.0), Case(10, 0.1)], 2),
}
ROW_LIMIT_S = 60.0  # an upload not done by then counts as failed (issue 15: 70 % within 60 s)


def ideal_s(items: int, rtt_s: float, loss: float) -> float:
    """The upload time a perfect client gets on this link (issue 15): one round trip per
    item plus the COUNT's, each tried until both ways got through: (items + 1) x RTT / (1 - loss)^2."""
    return (items + 1) * rtt_s / (1.0 - loss) ** 2


def uploader(case: Case, sysid: int, rtt_s: float, variant: float) -> MissionUpload:
    """The transfer a row runs: paced by an estimator that knows the link's round trip
    (seeded with ``rtt_s``, as a GCS that has timed the vehicle before), or fixed timers."""
    items = mission_items(case.items, variant)
    if case.timers == "fixed":
        return MissionUpload(sysid, 1, items, timeouts=TransferTimeouts.from_link(rtt_s, case.loss))
    return MissionUpload(sysid, 1, items, timeouts=TransferTimeouts.paced(RttEstimator.seeded(rtt_s), case.loss))


def run_uploads(preset: str, say: Callable[[str], None] = lambda s: None,
                autopilot: str = "ardupilot") -> list[dict[str, Any]]:
    """The ``antijam bench`` upload section (``preset`` a key of ``CASES``): one row per case."""
    cases, runs = CASES[preset]
    out = []
    with stub(runs, 1.0, ("--autopilot", autopilot)) as (_proc, base):
        rtts: dict[float, float] = {}
        for k, case in enumerate(cases):
            if case.delay_s not in rtts:
                rtts[case.delay_s] = link_rtt(base, case.delay_s, 5 if preset == "smoke" else 20)
                say(f"upload: RTT {rtts[case.delay_s] * 1e3:.2f} ms through the relay ({case.delay_s * 1e3:.0f} ms each way)")
            row = _bench_row(base, case, runs, rtts[case.delay_s], seed=100 * k)
            row["autopilot"] = autopilot
            say(f"upload: {case.items} items at {case.loss:.0%} loss, {row['delay_ms']} ms delay, {case.timers} timers: "
                f"median {row['median_s']} s ({row['over_ideal']}x ideal), {row['ok']}/{runs} ok")
            out.append(row)
    return out


def link_rtt(base: int, delay_s: float, samples: int) -> float:
    """Median COMMAND_LONG round trip (s) to vehicle 1 through a clean relay with ``delay_s``."""
    relay = LossyRelay(("127.0.0.1", base), 0.0, delay_s=delay_s)
    link = Link("bench", f"udpout:127.0.0.1:{relay.port}")
    try:
        if not hello([link])[0]:
            raise RuntimeError("the stub vehicle did not answer")
        return measure_rtt(link, samples)
    finally:
        link.close()
        relay.close()


def _bench_row(base: int, case: Case, runs: int, rtt: float, seed: int) -> dict[str, Any]:
    relays = [LossyRelay(("127.0.0.1", base + r), case.loss, seed=seed + r, delay_s=case.delay_s) for r in range(runs)]
    links = [Link(f"bench{r}", f"udpout:127.0.0.1:{relay.port}") for r, relay in enumerate(relays)]
    try:
        hello(links, 120.0)
        machines = [uploader(case, r + 1, rtt, variant=seed + r) for r in range(runs)]
        outs = drive(list(zip(links, machines)), ROW_LIMIT_S)
    finally:
        for link, relay in zip(links, relays):
            link.close()
            relay.close()
    times = [o.wall_s if o.ok else ROW_LIMIT_S for o in outs]
    ideal = ideal_s(case.items, rtt, case.loss)
    median = statistics.median(times)
    return {"items": case.items, "loss": case.loss, "delay_ms": round(case.delay_s * 1e3), "timers": case.timers,
            "runs": runs, "ok": sum(o.ok for o in outs), "median_s": round(median, 4),
            "p90_s": round(sorted(times)[math.ceil(0.9 * runs) - 1], 4), "max_s": round(max(times), 4),
            "retries_mean": round(statistics.mean(m.retries for m in machines), 1),
            "restarts_mean": round(statistics.mean(m.restarts for m in machines), 2),
            "rtt_ms": round(rtt * 1e3, 3), "srtt_ms": _learned_ms(machines), "ideal_s": round(ideal, 4),
            "over_ideal": round(median / ideal, 1)}


def _learned_ms(machines: list[MissionUpload]) -> float | None:
    """Median SRTT (ms) the row's estimators ended with: the round trip under the row's own
    load (all its uploads at once), where ``rtt_ms`` is one idle link's."""
    srtts = [m.rtt.srtt_s for m in machines if m.rtt.srtt_s is not None]
    return round(statistics.median(srtts) * 1e3, 3) if srtts else None
