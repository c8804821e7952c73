"""``report.json`` of a demo run (DESIGN "Demo report"): the stub's ground truth plus the
GCS's own counters and estimates. The GCS never sees the truth while it flies; this is
only read afterwards.

Fields: ``reached`` (sysids that reached the target), ``jammed`` (sysids ever inside a
danger radius), ``regrouped`` (the survivors all reached the target and form one
connected communication graph there: every vehicle within comm range of the group),
``min_clearance_m`` (smallest distance from any vehicle to any danger-zone edge;
negative inside), ``min_separation_m`` and ``separation`` (the closest two airborne vehicles
came, 3-D, which two and when: the stub's truth, ``sitl_stub.truth``), ``mission_time_s`` (vehicle seconds from the first mission upload to
the last arrival, or to the end of the run), ``path_length_m`` (per sysid),
``estimate_error_m`` (jammer position error over time, with the swarm's distance to
the jammer), ``uploads`` (missions uploaded, retries, failures).

Against the known-jammer optimum (``gcs.control.optimum``; docs/PATHS.md): per sysid
``path_optimum_m`` (the shortest path from where it started to where it ended outside
every true danger disc; None for a vehicle that ended inside one) and ``clearance_m``
(its own smallest distance to the true ``P_tau`` contour, from the truth file); the discs
are the truth file's ``discs``: a paper jammer's ``r_tau`` disc, and for a sinr jammer the
disc round it that encloses its whole true zone (``models.world.field``). That is
conservative: a sinr zone is not round, so the optimum round its enclosing disc is
longer than the truly shortest path and ``path_ratio`` reads a little better than the
flight was; ``clearance_m`` is measured to the true contour. For the swarm ``path_ratio`` (flown over
optimum, pooled over vehicles), ``path_ratio_worst`` (the worst vehicle's),
``optimum_time_s`` (the longest optimum at cruise speed: the last arrival of a swarm that
knew the jammer) and ``time_ratio`` (``mission_time_s`` over it).
"""
from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcs.control.optimum import optimum_length_m, pooled_ratio, worst_ratio

# A vehicle within this of its formation slot at the end has reached the target (m).
REACHED_RADIUS_M = 5.0
# A daemon runs for days (issue 13: the record grew every tick): the record keeps the newest
# estimates (at 2 Hz, 2.8 h of them), the first alerts (what report.json shows), the newest
# ones (what status shows) and the distinct alert texts already said, each bounded.
MAX_ESTIMATES = 20_000
FIRST_ALERTS = 50
RECENT_ALERTS = 50
MAX_ALERT_TEXTS = 1024


@dataclass
class GcsRecord:
    """What the GCS itself counted during a run (vehicle seconds, local metres)."""

    goals: dict[int, tuple[float, float]] = field(default_factory=dict)
    first_upload_t: float | None = None
    arrival_t: dict[int, float] = field(default_factory=dict)
    end_t: float = 0.0
    estimates: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=MAX_ESTIMATES))  # {t, x, y, r_tau_m, zone_std_m, centroid}
    estimates_dropped: int = 0  # the oldest, pushed out of ``estimates``
    uploads: dict[str, int] = field(default_factory=lambda: {"missions": 0, "retries": 0, "failures": 0})
    replans: int = 0
    alerts: list[str] = field(default_factory=list)  # the first FIRST_ALERTS distinct ones
    recent_alerts: deque[str] = field(default_factory=lambda: deque(maxlen=RECENT_ALERTS))
    alerts_total: int = 0  # distinct alerts said, all of them
    # wall s from the tick that decided a plan to the vehicle's ACCEPTED (missions) and, for an
    # urgent one, to its DO_REPOSITION's COMMAND_ACK: what a vehicle waits for before it turns
    reaction_mission_s: list[float] = field(default_factory=list)
    reaction_reposition_s: list[float] = field(default_factory=list)
    _said: dict[str, None] = field(default_factory=dict, repr=False)  # alert texts, oldest first

    def add_estimate(self, entry: dict[str, Any]) -> None:
        """Keep ``entry``; the oldest goes (and is counted) once MAX_ESTIMATES are kept."""
        if len(self.estimates) == self.estimates.maxlen:
            self.estimates_dropped += 1
        self.estimates.append(entry)

    def said(self, alert: str) -> bool:
        """Whether ``alert`` was recorded already (among the last MAX_ALERT_TEXTS texts)."""
        return alert in self._said

    def add_alert(self, alert: str) -> bool:
        """Record ``alert`` once; True when it is new. A text forgotten (MAX_ALERT_TEXTS
        newer ones since) counts as new again: said twice a long time apart, not lost."""
        if alert in self._said:
            return False
        self._said[alert] = None
        if len(self._said) > MAX_ALERT_TEXTS:
            del self._said[next(iter(self._said))]
        if len(self.alerts) < FIRST_ALERTS:
            self.alerts.append(alert)
        self.recent_alerts.append(alert)
        self.alerts_total += 1
        return True


def _connected(points: list[tuple[float, float]], range_m: float) -> bool:
    if len(points) <= 1:
        return True
    seen, todo = {0}, [0]
    while todo:
        i = todo.pop()
        for j, q in enumerate(points):
            if j not in seen and math.dist(points[i], q) <= range_m + 1e-6:
                seen.add(j)
                todo.append(j)
    return len(seen) == len(points)


def _estimate_errors(truth_jammers: list[dict[str, Any]], rec: GcsRecord) -> list[dict[str, float]]:
    """Per estimate: distance to the nearest true jammer and the swarm's distance to it (m)."""
    if not truth_jammers:
        return []
    jams = np.array([[j["x"], j["y"]] for j in truth_jammers], dtype=float)
    out = []
    for e in rec.estimates:
        d = np.linalg.norm(jams - np.array([e["x"], e["y"]]), axis=1)
        i = int(np.argmin(d))
        cx, cy = e["centroid"]
        row = {"t": round(e["t"], 2), "error_m": round(float(d[i]), 2),
               "swarm_distance_m": round(float(math.dist((cx, cy), jams[i])), 2)}
        for key in ("r_tau_m", "zone_std_m"):  # the estimate's own danger radius and its stated uncertainty
            if key in e and math.isfinite(e[key]):
                row[key] = round(float(e[key]), 2)
        out.append(row)
    return out


def _true_discs(truth: dict[str, Any]) -> list[tuple[float, float, float]]:
    """The truth file's discs enclosing each jammer's P_tau zone (older files: each jammer's r_tau)."""
    if "discs" in truth:
        return [(float(x), float(y), float(r)) for x, y, r in truth["discs"]]
    return [(float(j["x"]), float(j["y"]), float(j["r_tau_m"])) for j in truth.get("jammers", [])]


def _optimum(truth: dict[str, Any], vehicles: dict[int, dict[str, Any]], mission_time_s: float,
             speed_mps: float | None) -> dict[str, Any]:
    """The fields measured against the known-jammer optimum (module doc)."""
    discs = _true_discs(truth)
    flown = {s: float(v.get("path_length_m", 0.0)) for s, v in vehicles.items()}
    opt: dict[int, float | None] = {}
    for s, v in vehicles.items():
        track = v.get("track") or []
        start = (float(track[0][1]), float(track[0][2])) if track else None
        opt[s] = None if start is None else optimum_length_m(start, (float(v["x"]), float(v["y"])), discs)
    longest = max((o for o in opt.values() if o is not None), default=None)
    t_opt = longest / speed_mps if longest is not None and speed_mps else None
    return {
        "path_optimum_m": {str(s): None if o is None else round(o, 2) for s, o in sorted(opt.items())},
        "clearance_m": {str(s): _finite(v.get("min_clearance_m")) for s, v in sorted(vehicles.items())},
        "path_ratio": _rounded(pooled_ratio(flown, opt)),
        "path_ratio_worst": _rounded(worst_ratio(flown, opt)),
        "optimum_time_s": None if t_opt is None else round(t_opt, 2),
        "time_ratio": _rounded(mission_time_s / t_opt if t_opt else None),
    }


def build_report(truth: dict[str, Any], rec: GcsRecord, comm_range_m: float,
                 speed_mps: float | None = None) -> dict[str, Any]:
    """The report as DESIGN's contract, from the stub's truth file and the GCS's record;
    ``speed_mps``: the cruise speed the optimum's time is flown at."""
    vehicles = {int(k): v for k, v in truth.get("vehicles", {}).items()}
    jammed = sorted(s for s, v in vehicles.items() if v.get("jammed"))
    reached = []
    for s, v in sorted(vehicles.items()):
        goal = rec.goals.get(s)
        if s in jammed or goal is None:
            continue
        if math.dist((v["x"], v["y"]), goal) <= REACHED_RADIUS_M:
            reached.append(s)
    survivors = [s for s in vehicles if s not in jammed]
    regrouped = bool(survivors) and set(survivors) <= set(reached) and _connected(
        [(vehicles[s]["x"], vehicles[s]["y"]) for s in survivors], comm_range_m)
    start = rec.first_upload_t if rec.first_upload_t is not None else 0.0
    done = [rec.arrival_t[s] for s in reached if s in rec.arrival_t]
    end = max(done) if reached and len(done) == len(reached) and set(reached) == set(survivors) else rec.end_t
    mission_time_s = round(max(end - start, 0.0), 2)
    return {
        "reached": reached,
        "jammed": jammed,
        "regrouped": regrouped,
        "min_clearance_m": _finite(truth.get("min_clearance_m")),
        "min_separation_m": _finite(truth.get("min_separation_m")),
        "separation": truth.get("separation") if isinstance(truth.get("separation"), dict) else None,
        "mission_time_s": mission_time_s,
        "path_length_m": {str(s): round(float(v.get("path_length_m", 0.0)), 2) for s, v in sorted(vehicles.items())},
        **_optimum(truth, vehicles, mission_time_s, speed_mps),
        "estimate_error_m": _estimate_errors(truth.get("jammers", []), rec),
        "uploads": dict(rec.uploads),
        "reaction_s": {**_spread(rec.reaction_mission_s), "reposition": _spread(rec.reaction_reposition_s)},
        "replans": rec.replans,
        "alerts": rec.alerts[:50],
        "vehicles": len(vehicles),
        "t_s": truth.get("t_s"),
    }


def write_report(path: str | Path, report: dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


def _spread(xs: list[float]) -> dict[str, Any]:
    """Median, max and count of some wall-second times (None when there were none)."""
    ys = sorted(xs)
    if not ys:
        return {"median": None, "max": None, "n": 0}
    mid = len(ys) // 2
    median = ys[mid] if len(ys) % 2 else 0.5 * (ys[mid - 1] + ys[mid])
    return {"median": round(median, 3), "max": round(ys[-1], 3), "n": len(ys)}


def _rounded(v: float | None) -> float | None:
    return None if v is None else round(v, 4)


def _finite(v: Any) -> float | None:
    """A JSON-safe number: None for missing or infinite (no jammer at all)."""
    return round(float(v), 3) if v is not None and math.isfinite(float(v)) else None
