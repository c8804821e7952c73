"""Tick latency: what the GCS controller does once per control period, for N vehicles.

A synthetic flight, no sockets: N vehicles in a grid formation fly toward a target past
one jammer (``models.world.jamming``), each tick measuring P over a window of 100 packets
(binomial noise, as the stub's radios) and dP/dt; every tick calls the very code
``gcs.app.service.Service.tick`` calls, ``Controller.tick`` with the tracker the GCS flies
with (``models.estimator.tracker.Tracker``, warmed up as ``gcs.app.assembly.make_estimator`` does),
so the time covers the estimator (sliding-window fit, reseeds, splits; the GCN seeds
on reseed ticks), the zones, the re-plan test for every vehicle and the re-plans
themselves. Missions are "uploaded" at once and the vehicles follow them at cruise
speed, so re-plans happen when a real flight would have them.

The graph itself (the paper's A_ij) is timed apart, dense (N x N, what the GCN reads)
against a sparse cell-list form, to show where each pays.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.bench.stats import reference_ms, summary, timed
from gcs.control.controller import ControlParams, Controller, VehicleView
from models.world import formation
from models.world.jamming import Jammer, disruption, disruption_rate
from models.estimator.snapshot import Estimate, Snapshot

LOOP_HZ = 2.0  # GcsConfig.loop_hz default (vehicle Hz)
SPEED_MPS = 5.0
SPACING_M = 10.0
COMM_RANGE_M = 20.0
WINDOW_PACKETS = 100
JAMMER_A = 0.966  # r_tau ~ 20 m at P_tau = 0.5 (the paper's scale)


@dataclass
class TimedEstimator:
    """Wraps the tracker: records how long each ``update`` takes (wall ms)."""

    inner: Any
    samples_ms: list[float] = field(default_factory=list)

    def update(self, snapshot: Snapshot) -> Estimate:
        import time

        t0 = time.perf_counter()
        est = self.inner.update(snapshot)
        self.samples_ms.append((time.perf_counter() - t0) * 1e3)
        return est


def make_tracker() -> Any:
    """The GCS's tracker with its config defaults, warmed up (torch and the GCN loaded)."""
    from gcs.app.config import GcsConfig
    from gcs.app.assembly import make_estimator

    return make_estimator(GcsConfig())


class Flight:
    """N vehicles, one jammer ahead, a target beyond; vehicles follow what they were sent."""

    def __init__(self, n: int, seed: int = 1) -> None:
        self.n = n
        self.rng = np.random.default_rng(seed)
        self.pos = formation.slots(n, "grid", SPACING_M, 0.0)
        front = float(self.pos[:, 0].max())
        self.jammer = Jammer(x=front + 80.0, y=SPACING_M / 2, A=JAMMER_A)
        self.target = (front + 300.0, 0.0)
        self.vel = np.tile([SPEED_MPS, 0.0], (n, 1))
        self.paths: dict[int, NDArray[np.float64]] = {}
        self.seq = np.ones(n, dtype=int)
        self.versions = np.zeros(n, dtype=int)

    def snapshot(self, t: float) -> Snapshot:
        p_true = disruption(self.pos, [self.jammer])
        p = self.rng.binomial(WINDOW_PACKETS, p_true) / WINDOW_PACKETS
        dpdt = disruption_rate(self.pos, self.vel, [self.jammer])
        return Snapshot(self.pos.copy(), self.vel.copy(), p, dpdt, COMM_RANGE_M, 0.5, 1.0, WINDOW_PACKETS, t)

    def views(self) -> list[VehicleView]:
        return [VehicleView(i + 1, float(x), float(y), True, int(self.seq[i]), False, int(self.versions[i]))
                for i, (x, y) in enumerate(self.pos)]

    def take(self, uploads: list[Any]) -> None:
        """Missions reach the vehicles at once; each flies from item 1."""
        for r in uploads:
            i = r.sysid - 1
            self.paths[i] = np.asarray(r.waypoints, dtype=float).reshape(-1, 2)
            self.seq[i], self.versions[i] = 1, r.version

    def fly(self, dt_s: float) -> None:
        """Every vehicle flies ``dt_s`` along its mission (reaching waypoints on the way)."""
        for i, path in self.paths.items():
            left = SPEED_MPS * dt_s
            while left > 0 and self.seq[i] - 1 < len(path):
                d = path[self.seq[i] - 1] - self.pos[i]
                dist = math.hypot(d[0], d[1])
                if dist <= left:
                    self.pos[i], left = path[self.seq[i] - 1].copy(), left - dist
                    self.seq[i] += 1
                else:
                    self.vel[i] = d / dist * SPEED_MPS
                    self.pos[i] += self.vel[i] * dt_s * (left / (SPEED_MPS * dt_s))
                    left = 0.0


def run_ticks(n: int, ticks: int, tracker: Any, say: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Fly ``ticks`` control ticks of ``n`` vehicles; tick/estimator timings (ms, wall and CPU)."""
    tracker.reset()
    est = TimedEstimator(tracker)
    flight = Flight(n)
    ctl = Controller(ControlParams(target=flight.target, formation="grid", spacing_m=SPACING_M,
                                   comm_range_m=COMM_RANGE_M), est)
    wall, cpu, replan_ms = [], [], []
    ref = reference_ms()
    for k in range(ticks):
        t = k / LOOP_HZ
        snap, views = flight.snapshot(t), flight.views()
        out: dict[str, Any] = {}
        w, c = timed(lambda: out.setdefault("d", ctl.tick(t, snap, views, start=True, reaction_m=SPEED_MPS)))
        d = out["d"]
        if k > 0:  # the first tick assigns slots and plans from scratch: reported apart
            wall.append(w)
            cpu.append(c)
            if d.replanned:
                replan_ms.append(w)
        else:
            first_ms = w
        flight.take(d.uploads)
        flight.fly(1.0 / LOOP_HZ)
        if k % max(1, ticks // 5) == 0:
            say(f"tick N={n}: {k + 1}/{ticks} ticks, last {w:.1f} ms")
    s = summary(wall)
    return {
        "n": n, "ticks": len(wall), "median": s["median"], "p99": s["p99"], "mean": s["mean"], "max": s["max"],
        "cpu_median": summary(cpu)["median"], "cpu_p99": summary(cpu)["p99"],
        "estimator_median": summary(est.samples_ms[1:])["median"], "estimator_p99": summary(est.samples_ms[1:])["p99"],
        "replans": len(replan_ms), "replan_median": summary(replan_ms)["median"], "first_tick_ms": round(first_ms, 2),
        "window_measurements": int(tracker.n_measurements), "reference_ms": ref,
        "median_in_reference_units": round(s["median"] / ref, 2) if ref > 0 else None,
    }


# ---- the graph: dense against sparse ------------------------------------------------
def dense_adjacency(pos: NDArray[np.float64], r: float) -> NDArray[np.bool_]:
    """A_ij (N, N) as the GCN features build it: all N^2 distances."""
    d2 = np.sum((pos[:, None, :] - pos[None, :, :]) ** 2, axis=-1)
    a = d2 <= r * r
    np.fill_diagonal(a, False)
    return a


def sparse_edges(pos: NDArray[np.float64], r: float) -> NDArray[np.int64]:
    """The same graph as an edge list (E, 2), i < j, from a cell list of side ``r``: only
    vehicles in the same or a neighbouring cell are compared, O(N * neighbours)."""
    cell = np.floor(pos / r).astype(np.int64)
    cell -= cell.min(axis=0)
    width = int(cell[:, 1].max()) + 3
    key = (cell[:, 0] + 1) * width + (cell[:, 1] + 1)
    order = np.argsort(key, kind="stable")
    skey = key[order]
    out = []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            lo = np.searchsorted(skey, key + dx * width + dy, "left")
            hi = np.searchsorted(skey, key + dx * width + dy, "right")
            cnt = hi - lo
            i = np.repeat(np.arange(len(pos)), cnt)
            j = order[np.repeat(lo, cnt) + (np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt))]
            keep = (i < j) & (np.sum((pos[i] - pos[j]) ** 2, axis=1) <= r * r)
            out.append(np.stack([i[keep], j[keep]], axis=1))
    return np.concatenate(out)


def graph_costs(n: int, repeats: int) -> dict[str, Any]:
    """Median ms of the dense and the sparse graph of ``n`` vehicles in formation, and the edge count."""
    pos = formation.slots(n, "grid", SPACING_M, 0.0)
    dense = [timed(lambda: dense_adjacency(pos, COMM_RANGE_M))[0] for _ in range(repeats)]
    sparse = [timed(lambda: sparse_edges(pos, COMM_RANGE_M))[0] for _ in range(repeats)]
    edges = sparse_edges(pos, COMM_RANGE_M)
    assert len(edges) * 2 == int(dense_adjacency(pos, COMM_RANGE_M).sum()), "sparse and dense graphs differ"
    return {"n": n, "dense_ms": summary(dense)["median"], "sparse_ms": summary(sparse)["median"], "edges": int(len(edges))}
