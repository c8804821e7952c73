"""``antijam estimate``: jammer estimates for snapshots read as JSON lines on stdin.

One snapshot a line::

    {"comm_range_m": 20, "vehicles": [{"x": .., "y": .., "vx": .., "vy": .., "p": .., "dpdt": ..}, ...]}

with optional ``p_tau`` (0.5), ``k`` (1) and ``window_packets`` (P counted from windows of
that many packets; without it P is taken as log-normal with ``--lognormal-sigma``).
``vx``, ``vy`` and ``dpdt`` may be left out (0). Each line is estimated on its own by the
snapshot estimator (``models.estimator.snapshot_estimator``) and answered by one JSON line::

    {"x": .., "y": .., "A": .., "r_tau_m": .., "cov_xy": [[..]], "pos_std_m": .., "r_tau_std_m": .., "informative": true}

Where no vehicle measured any loss, nothing locates the jammer: ``informative`` is false,
the position, strength and uncertainties are null, and ``min_distance_r_tau`` says the
jammer is at least that many of its danger radii from every vehicle (95%).

A bad line (not JSON, a missing or unknown key, NaN, p outside [0, 1]) is answered by
``{"error": "line N: field: reason"}`` on stdout and the same on stderr; the run goes on,
and the exit status is 2 if any line was bad.
"""
from __future__ import annotations

import argparse
import json
import sys
from typing import IO, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from gcs.cli import CliError
from models.estimator.likelihood import noise_for
from models.estimator.snapshot import Snapshot


EPILOG = """input: one JSON snapshot a line on stdin, e.g.
  {"comm_range_m": 20, "vehicles": [{"x": 140, "y": 0, "p": 0.3}, {"x": 160, "y": 10, "p": 0.2}, {"x": 150, "y": -12, "p": 0.25}]}
  per vehicle x, y (m), p (measured loss P in [0, 1]); optional vx, vy (m/s), dpdt (1/s);
  per line optional p_tau (0.5), k (1), window_packets (P counted over windows of N packets).
output: one JSON line per snapshot:
  {"x", "y", "A", "r_tau_m", "cov_xy", "pos_std_m", "r_tau_std_m", "informative"}
  a bad line is answered by {"error": "line N: field: reason"} (exit status 2 at the end)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class VehicleIn(_Strict):
    x: float = Field(description="east (m, local frame)")
    y: float = Field(description="north (m, local frame)")
    vx: float = Field(0.0, description="velocity east (m/s)")
    vy: float = Field(0.0, description="velocity north (m/s)")
    p: float = Field(ge=0.0, le=1.0, description="measured disruption probability")
    dpdt: float = Field(0.0, description="measured dP/dt (1/s)")


class SnapshotIn(_Strict):
    comm_range_m: float = Field(gt=0, description="maximum inter-vehicle communication range (m)")
    vehicles: list[VehicleIn] = Field(min_length=1, description="one entry per vehicle")
    p_tau: float = Field(0.5, gt=0, lt=1, description="loss threshold P_tau")
    k: float = Field(1.0, gt=0, le=1, description="jamming constant k")
    window_packets: int | None = Field(None, ge=1, description="packets per measurement window (absent: log-normal)")

    @model_validator(mode="after")
    def _threshold_below_k(self) -> "SnapshotIn":
        if not self.p_tau < self.k:  # P = k A^r never reaches P_tau: no danger radius
            raise ValueError(f"p_tau: must be below k ({self.k})")
        return self

    def to_snapshot(self) -> Snapshot:
        v = self.vehicles
        return Snapshot(
            positions=np.array([[a.x, a.y] for a in v], dtype=float),
            velocities=np.array([[a.vx, a.vy] for a in v], dtype=float),
            p=np.array([a.p for a in v], dtype=float),
            dpdt=np.array([a.dpdt for a in v], dtype=float),
            comm_range_m=self.comm_range_m, p_tau=self.p_tau, k=self.k, window_packets=self.window_packets,
        )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--no-gcn", action="store_true", help="fit without the GCN's seed (maximum likelihood from a grid)")
    parser.add_argument("--weights", default=None, help="GCN weights (folder or .pt) instead of the shipped ones")
    parser.add_argument("--lognormal-sigma", type=float, default=0.1, help="sigma of P's log-normal noise when a line has no window_packets")


def _validation_message(err: ValidationError) -> str:
    e = err.errors()[0]
    if not e["loc"] and e["type"] == "value_error":  # a check across fields names its own field
        return str(e["ctx"]["error"])
    where = ".".join(str(p) for p in e["loc"]) or "(top level)"
    msg = "unknown key" if e["type"] == "extra_forbidden" else e["msg"]
    return f"{where}: {msg}"


def parse_line(text: str) -> SnapshotIn:
    """One input line as a validated snapshot; ``ValueError`` with 'field: reason' if bad."""
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"not JSON: {e.msg} at column {e.colno}") from None
    if not isinstance(raw, dict):
        raise ValueError("(top level): expected a JSON object")
    try:
        return SnapshotIn.model_validate(raw)
    except ValidationError as e:
        raise ValueError(_validation_message(e)) from None


def answer(estimate: Any, snapshot: Snapshot, lognormal_sigma: float) -> dict[str, Any]:
    """The output line for one estimate."""
    from models.estimator.snapshot_estimator import distance_bound_ratio

    if not estimate.informative or not estimate.jammers:
        ratio = distance_bound_ratio(noise_for(snapshot.window_packets, lognormal_sigma), snapshot.p_tau, snapshot.k)
        keys = ("x", "y", "A", "r_tau_m", "cov_xy", "pos_std_m", "r_tau_std_m")
        return {**{k: None for k in keys}, "informative": False, "min_distance_r_tau": ratio}
    return {**estimate.jammers[0].to_dict(), "informative": True}


def _one_thread() -> None:
    """Small graphs: torch's thread pool only adds contention (2-core machines above all)."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def run(args: argparse.Namespace, stdin: IO[str] | None = None, stdout: IO[str] | None = None) -> int:
    from models.estimator.snapshot_estimator import SnapshotEstimator

    src, out = stdin or sys.stdin, stdout or sys.stdout
    _one_thread()
    estimator = SnapshotEstimator(use_gcn=not args.no_gcn, lognormal_sigma=args.lognormal_sigma, weights=args.weights)
    if args.weights and not estimator.has_gcn:
        raise CliError(f"--weights {args.weights}: the GCN weights do not load")
    bad = 0
    for number, text in enumerate(src, start=1):
        if not text.strip():
            continue
        try:
            snap = parse_line(text).to_snapshot()
        except ValueError as e:
            bad += 1
            msg = f"line {number}: {e}"
            print(json.dumps({"error": msg}), file=out, flush=True)
            print(f"antijam estimate: error: {msg}", file=sys.stderr, flush=True)
            continue
        print(json.dumps(answer(estimator.estimate(snap), snap, args.lognormal_sigma)), file=out, flush=True)
    return 2 if bad else 0
