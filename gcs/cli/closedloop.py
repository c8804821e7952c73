"""A closed-loop flight in one process, for studies of the planner (``antijam margins --closed-loop``).

Not the product's flight (``gcs.app.run.fly`` is: the stub as its own process, MAVLink over
UDP); this one steps the same tracker and the same controller against a kinematic swarm,
so that planner settings can be compared on the same scenarios without the machine's load
in the numbers (a loaded machine delays uploads by seconds of wall time, which at
``--speed 10`` is tens of metres of flight). What it models, in vehicle time:

- vehicles start in their formation slots (``sitl_stub.server.start_positions``' rule), are
  airborne and ready, fly their waypoints at the cruise speed, turning on the spot;
- each tick (``loop_hz`` of the GCS config, 2 Hz) every vehicle measures P as lost packets of
  a 100-packet window (``models.world.measurement``, binomial), dP/dt over 1 s, and reports it
  as ``JAM_P`` does (``Snapshot.p_reported``: without it the estimator took P for link loss
  after its ``blind_after_s``, and the zones were those of a flight without ``JAM_P``);
- a mission the controller hands out takes effect ``UPLOAD_S`` later (no reposition);
- the controller is told the reaction distance the service would tell it at ``--speed 10``;
- each vehicle's link loses each of its ``FRAMES_HZ`` frames a second with its true P, counted
  into the same loss windows the service keeps (``gcs.fleet.loss``), and the swarm flies the
  speed the caution orders (``Decision.speed``, ``gcs.control.caution``): without it the closed
  loop flew at the cruise all the way, where a real flight crawls at 1.2-1.6 m/s while loss
  rises and no zone explains it (docs/PATHS.md, eighth pass).

The score is ``gcs.cli.sweep.score``'s: flown over the known-jammer optimum, the clearance
kept to a true danger disc, the vehicles jammed (combined P above P_tau at any step).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from models.world.scenario import Scenario

UPLOAD_S = 1.0  # vehicle s from a decision to the mission flown (~0.1 s wall at --speed 10)
CLOCK_RATE = 10.0  # vehicle s per wall s the service's delays are counted at (--speed 10)
# frames a vehicle sends a second: the stub's telemetry streams (sitl_stub.telemetry.STREAMS)
FRAMES_HZ = 36
STEP_S = 0.5
MAX_T_S = 200.0


def fly(sc: Scenario, margin: float | None = None, estimator: Any = None, rng_seed: int = 0,
        caution: bool = True) -> dict[str, Any]:
    """Fly ``sc`` once in this process; the sweep's score fields. ``caution`` False: the swarm flies
    the cruise whatever the caution orders (the closed loop before session 16)."""
    from gcs.app.assembly import control_params, make_estimator
    from gcs.app.service import LOSS_LAG_S, REACTION_TURN_S, REACTION_WALL_S
    from gcs.app.config import config_for_scenario
    from gcs.control.controller import Controller, VehicleView
    from gcs.control.optimum import optimum_length_m, pooled_ratio, worst_ratio
    from gcs.fleet.loss import LossWindows
    from models.estimator.snapshot import Snapshot
    from models.world.formation import slots
    from models.world.jamming import disruption

    cfg = config_for_scenario(sc, 14540, **({} if margin is None else {"margin": margin}))
    est = estimator if estimator is not None else make_estimator(cfg)
    est.reset()
    ctl = Controller(control_params(cfg), est)
    rng = np.random.default_rng([rng_seed, sc.seed])
    jams = sc.jammer_list()
    p_tau = sc.world.p_tau
    sw, tgt = sc.swarm, sc.target
    speed = cfg.speed_mps
    pos = np.array([sw.start.x, sw.start.y]) + slots(sw.vehicles, sw.formation, sw.spacing_m,
                                                     math.atan2(tgt.y - sw.start.y, tgt.x - sw.start.x))
    n = len(pos)
    start = pos.copy()
    wps: list[np.ndarray | None] = [None] * n
    seq, ver = [0] * n, [0] * n
    pending: list[tuple[float, int, np.ndarray, int]] = []
    vel = np.zeros((n, 2))
    history: list[np.ndarray] = []
    flown = np.zeros(n)
    centres = np.array([[j.x, j.y] for j in jams]).reshape(-1, 2)
    radii = np.array([j.r_tau(p_tau) for j in jams])
    clearance = np.full(n, math.inf)
    jammed = np.zeros(n, dtype=bool)
    act_s = CLOCK_RATE * REACTION_WALL_S + REACTION_TURN_S  # gcs.app.service: the upload's wall time and the turn
    reaction_m = speed * act_s  # (the controller adds the tick period)
    cycle_s = 1.0 / cfg.loop_hz + act_s + LOSS_LAG_S  # ... and the loss window's lag
    mps = np.full(n, speed)  # each vehicle's speed: the cruise, or what the caution ordered
    loss = [LossWindows() for _ in range(n)]
    sent = np.zeros(n, dtype=np.int64)
    received = np.zeros(n, dtype=np.int64)
    slowed_s = 0.0  # vehicle s with some vehicle below the cruise
    separation = math.inf  # the closest two vehicles came (m), in the plane: the closed loop flies no altitude
    t, end_t, first_t = 0.0, None, None
    while t < MAX_T_S:
        p_true = disruption(pos, jams)
        jammed |= p_true > p_tau
        if len(radii):
            clearance = np.minimum(clearance, (np.linalg.norm(pos[:, None] - centres[None], axis=-1) - radii).min(axis=1))
        pm = rng.binomial(100, np.clip(p_true, 0.0, 1.0)) / 100.0
        history.append(pm)
        dpdt = pm - history[-3] if len(history) >= 3 else np.zeros(n)
        snap = Snapshot(pos.copy(), vel.copy(), pm, dpdt, sc.world.comm_range_m, p_tau, sc.world.k, 100, t,
                        p_reported=np.ones(n, dtype=bool))  # JAM_P, as the sweep's vehicles report it
        frames = rng.poisson(FRAMES_HZ * STEP_S, n)
        sent += frames
        received += np.where(jammed, 0, rng.binomial(frames, 1.0 - np.clip(p_true, 0.0, 1.0)))
        for k in range(n):
            loss[k].observe(t, int(sent[k]), int(received[k]))
        views = [VehicleView(k + 1, float(pos[k, 0]), float(pos[k, 1]), True, seq[k] + 1 if wps[k] is not None else -1,
                             False, ver[k], float(pm[k]), loss=loss[k].trend() if loss[k].ready else None) for k in range(n)]
        d = ctl.tick(t, snap, views, start=True, reaction_m=reaction_m, clock_rate=CLOCK_RATE, speed_mps=speed, cycle_s=cycle_s)
        if d.speed is not None and caution:
            told = speed if d.speed.speed_mps is None else min(d.speed.speed_mps, speed)
            mps[:] = told
            for sysid, v in (d.speed.per_vehicle or {}).items():
                if 1 <= sysid <= n:
                    mps[sysid - 1] = min(v, speed)
        for r in d.uploads:
            pending.append((t + UPLOAD_S, r.sysid - 1, np.array(r.waypoints, dtype=float), r.version))
            first_t = t if first_t is None else first_t
        landed = [m for m in pending if m[0] <= t]
        pending = [m for m in pending if m[0] > t]
        for _, k, w, v in landed:
            wps[k], seq[k], ver[k] = w, 0, v
        slowed_s += STEP_S if np.any(mps < speed) else 0.0
        for k in range(n):
            vel[k] = _advance(pos, k, wps[k], seq, float(mps[k]) * STEP_S, flown) / STEP_S
        if n > 1:
            gaps = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
            separation = min(separation, float(gaps[np.triu_indices(n, 1)].min()))
        if t > 1.0 and not pending and all(w is not None and s >= len(w) for w, s in zip(wps, seq)):
            end_t = t
            break
        t += STEP_S
    discs = [(float(c[0]), float(c[1]), float(r)) for c, r in zip(centres, radii)]
    opt = {k: optimum_length_m((float(start[k, 0]), float(start[k, 1])), (float(pos[k, 0]), float(pos[k, 1])), discs)
           for k in range(n)}
    fl = {k: float(flown[k]) for k in range(n)}
    ok = [k for k in range(n) if opt[k] is not None]
    t_opt = max((opt[k] or 0.0 for k in ok), default=0.0) / speed
    goals = ctl.goals
    reached = sum(1 for k in range(n) if not jammed[k] and k + 1 in goals and math.dist(tuple(pos[k]), goals[k + 1]) <= 5.0)
    mission_s = (end_t if end_t is not None else t) - (first_t or 0.0)
    return {"ok": reached == n and not jammed.any(), "clearance": round(float(clearance.min()), 3) if len(radii) else None,
            "ratio": pooled_ratio(fl, opt), "worst": worst_ratio(fl, opt), "jammed": int(jammed.sum()),
            "flown_m": sum(fl[k] for k in ok), "optimum_m": sum(float(opt[k] or 0.0) for k in ok),
            "time_s": mission_s, "optimum_s": t_opt, "slowed_s": slowed_s,
            "vehicle_ratios": {k + 1: round(fl[k] / float(opt[k]), 4) for k in ok if opt[k]},
            "separation_m": round(separation, 2) if math.isfinite(separation) else None, "why": "" if reached == n else f"reached {reached}/{n}, jammed {int(jammed.sum())}"}


def _advance(pos: np.ndarray, k: int, path: np.ndarray | None, seq: list[int], step_m: float, flown: np.ndarray) -> np.ndarray:
    """Move vehicle ``k`` ``step_m`` along its waypoints (in place); the displacement."""
    before = pos[k].copy()
    left = step_m
    while path is not None and seq[k] < len(path) and left > 1e-9:
        d = path[seq[k]] - pos[k]
        dist = float(np.linalg.norm(d))
        if dist < 1e-6:
            seq[k] += 1
            continue
        go = min(dist, left)
        pos[k] += d / dist * go
        flown[k] += go
        left -= go
        if go >= dist - 1e-9:
            seq[k] += 1
    return pos[k] - before


_ESTIMATOR: dict[str, Any] = {}


def fly_scored(i: int, doc: str, margin: float | None) -> tuple[int, dict[str, Any]]:
    """``fly`` for a worker process: scenario ``i`` as JSON text; one tracker per process."""
    from gcs.app.assembly import make_estimator
    from gcs.app.config import config_for_scenario

    sc = Scenario.model_validate_json(doc)
    if "est" not in _ESTIMATOR:
        _ESTIMATOR["est"] = make_estimator(config_for_scenario(sc, 14540))
    return i, fly(sc, margin, _ESTIMATOR["est"])
