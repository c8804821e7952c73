"""Other parts of the swarm: vehicles flown by other GCS processes, heard over zenoh.

When a swarm outgrows one ground station, several GCS processes each own a part of it
(their own MAVLink endpoints) and publish their vehicles' telemetry on the shared keys
``antijam/<swarm>/vehicle/<sysid>/telemetry`` (DESIGN "Zenoh keys"). Every part
subscribes to those keys and merges the *other* parts' vehicles into the snapshot its
tracker estimates from, so every part estimates the jammer from the whole swarm's
measurements, and gives every part's first plan the whole swarm's positions, so each
part flies its vehicles to their own slots of one formation.

- ``PeerTable`` is the pure, thread-safe store: payload bytes in (zenoh's thread),
  rows of fresh remote vehicles out (the GCS's thread). Bad payloads are counted,
  never raised. A part's own vehicles (its own publications come back to it) are
  left out when rows are read, since the set of own vehicles grows as they are found.
- Age is wall time since receipt, turned into vehicle seconds by the measured clock
  rate: different autopilots' clocks (``time_boot_ms``) are not comparable, so a
  remote report's own ``t`` is not compared with ours. A report older than
  ``max_age_s`` vehicle seconds, or whose link the other part calls lost, is left out
  (its part stopped hearing it, or the part itself is gone).
- ``PeerVehicles`` is the zenoh adapter: one subscriber on the sink's session.
- ``gcs.control.slots.part_goals`` is the formation rule shared by every part.

Danger zones: each part plans around its own tracker's estimate, which sees every
part's measurements; the estimates other parts publish are not used (the estimate key
carries no owner, and they are fitted to the same data).
"""
from __future__ import annotations

import math

import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.edge import payloads
from models.estimator.snapshot import Snapshot

Array = NDArray[np.float64]
# Remote reports older than this are left out (vehicle seconds): a few control ticks...
MAX_AGE_S = 3.0
# ...but never younger than this (wall s): the fan-out publishes telemetry on the wall
# clock (5 Hz), so against a fast stub (x20: 3 vehicle s = 0.15 s) every row would be stale.
MIN_AGE_WALL_S = 1.0


@dataclass(frozen=True)
class PeerRows:
    """Fresh remote vehicles, by sysid: positions/velocities (N, 2) m, m/s; p, dpdt (N,);
    ``reported`` (N,): the P is the vehicle's own JAM_P (``p_source``), not link loss."""

    sysids: tuple[int, ...]
    positions: Array
    velocities: Array
    p: Array
    dpdt: Array
    reported: Array

    @property
    def n(self) -> int:
        return len(self.sysids)

    def points(self) -> list[tuple[int, float, float]]:
        """``(sysid, x, y)`` of each remote vehicle (local metres)."""
        return [(s, float(x), float(y)) for s, (x, y) in zip(self.sysids, self.positions)]


EMPTY_ROWS = PeerRows((), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool))


class PeerTable:
    """The latest telemetry of every vehicle heard from other parts (thread-safe)."""

    def __init__(self, max_age_s: float = MAX_AGE_S) -> None:
        self.max_age_s = max_age_s
        self._lock = threading.Lock()
        self._latest: dict[int, tuple[payloads.Telemetry, float]] = {}
        self.received = 0
        self.bad_payloads = 0

    def offer(self, key: str, data: bytes, now: float) -> bool:
        """One published document on a telemetry key, received at wall time ``now`` (s).
        False (and counted) when it is not valid telemetry for the sysid in its key."""
        try:
            doc = payloads.parse_payload(key, data)
        except payloads.PayloadError:
            doc = None
        if not isinstance(doc, payloads.Telemetry) or _key_sysid(key) != doc.sysid:
            self.count_bad()
            return False
        with self._lock:
            self.received += 1
            self._latest[doc.sysid] = (doc, now)
        return True

    def count_bad(self) -> None:
        with self._lock:
            self.bad_payloads += 1

    def rows(self, now: float, own: Collection[int], clock_rate: float = 1.0) -> PeerRows:
        """Remote vehicles fresh at wall time ``now``: not in ``own``, link not lost, received
        at most ``max_age_s`` vehicle seconds ago (``clock_rate``: vehicle s per wall s), or
        ``MIN_AGE_WALL_S`` wall seconds if that is longer."""
        with self._lock:
            items = sorted(self._latest.items())
        max_wall = max(self.max_age_s / max(clock_rate, 1e-3), MIN_AGE_WALL_S)
        keep = [doc for s, (doc, seen) in items
                if s not in own and doc.link != "lost" and now - seen <= max_wall and _finite_row(doc)]
        if not keep:
            return EMPTY_ROWS
        return PeerRows(
            sysids=tuple(d.sysid for d in keep),
            positions=np.array([[d.x, d.y] for d in keep], dtype=float),
            velocities=np.array([[d.vx, d.vy] for d in keep], dtype=float),
            p=np.array([d.p for d in keep], dtype=float),
            dpdt=np.array([d.dpdt for d in keep], dtype=float),
            reported=np.array([d.p_source == "reported" for d in keep], dtype=bool),
        )


def _finite_row(doc: payloads.Telemetry) -> bool:
    """Every number the tracker reads is finite (``parse_payload`` saw to it; this row is the
    tracker's last line: a bad one is left out, not fed in)."""
    return all(math.isfinite(v) for v in (doc.x, doc.y, doc.vx, doc.vy, doc.p, doc.dpdt))


def _key_sysid(key: str) -> int | None:
    """The sysid in ``antijam/<swarm>/vehicle/<sysid>/telemetry``, or None."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[2] != "vehicle" or parts[4] != "telemetry":
        return None
    return int(parts[3]) if parts[3].isdigit() else None


def merge_snapshot(own: Snapshot, rows: PeerRows) -> Snapshot:
    """The tracker's input: this part's vehicles followed by the other parts' (same time ``own.t``).

    Which P is a vehicle's own JAM_P (``p_reported``) is kept for every vehicle, and this part's
    radio readings (RADIO_STATUS) for its own, the others' unknown (NaN: the telemetry payload carries
    none). Dropped, as they once were, a two-part swarm's estimator read no JAM_P and no radio, took
    every P for link loss and flew the blind cruise."""
    if rows.n == 0:
        return own
    unknown = np.full(rows.n, np.nan)
    radio = lambda a: None if a is None else np.concatenate([np.asarray(a, dtype=float).reshape(-1), unknown])  # noqa: E731
    mine = np.zeros(own.n, dtype=bool) if own.p_reported is None else np.asarray(own.p_reported, dtype=bool).reshape(-1)
    return Snapshot(
        positions=np.vstack([own.positions.reshape(-1, 2), rows.positions]),
        velocities=np.vstack([own.velocities.reshape(-1, 2), rows.velocities]),
        p=np.concatenate([own.p, rows.p]),
        dpdt=np.concatenate([own.dpdt, rows.dpdt]),
        comm_range_m=own.comm_range_m, p_tau=own.p_tau, k=own.k,
        window_packets=own.window_packets, t=own.t,
        rssi_dbm=radio(own.rssi_dbm), noise_dbm=radio(own.noise_dbm), radio_t=radio(own.radio_t),
        p_reported=np.concatenate([mine, rows.reported]),
        p_t=radio(own.p_t),  # when each own P was measured; the others' unknown (counted every tick, as before)
    )


class PeerVehicles:
    """Subscribes to the swarm's telemetry on a zenoh session and keeps the other parts' vehicles.

    ``own_sysids`` is called on the caller's thread only (in ``snapshot_rows``); the zenoh
    callback only validates and stores."""

    def __init__(self, session: Any, swarm: str, own_sysids: Callable[[], Collection[int]],
                 max_age_s: float = MAX_AGE_S, clock: Callable[[], float] | None = None) -> None:
        self.table = PeerTable(max_age_s)
        self.own_sysids = own_sysids
        self._clock = clock or time.monotonic
        self._sub = session.declare_subscriber(f"antijam/{swarm}/vehicle/*/telemetry", self._on_sample)

    def _on_sample(self, sample: Any) -> None:
        try:
            self.table.offer(str(sample.key_expr), sample.payload.to_bytes(), self._clock())
        except Exception:  # zenoh's thread must never see our errors
            self.table.count_bad()

    def snapshot_rows(self, clock_rate: float = 1.0) -> PeerRows:
        """The other parts' fresh vehicles now (see ``PeerTable.rows``)."""
        return self.table.rows(self._clock(), set(self.own_sysids()), clock_rate)

    @property
    def bad_payloads(self) -> int:
        return self.table.bad_payloads

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # the session may be closed already
            pass
