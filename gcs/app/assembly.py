"""How the GCS's parts are built from the config and joined: the one place that wires them.

Configuration enters here (STYLE "Configuration enters at the edge"): ``make_station``
turns a ``GcsConfig`` into the plain values the sans-IO station and controller take;
``make_estimator`` warms up the tracker; ``operations_for`` hands the operator commands
the objects they act on (``gcs.app.orders.Collaborators``); ``run_daemon`` (``antijam
gcs``) builds the sinks, the station, the peers and the operator channel first and gives
them all to the ``Service`` constructor, so nothing is attached to it afterwards.
"""
from __future__ import annotations

import json
import threading
from collections.abc import Callable
from typing import Any

from gcs.app.config import GcsConfig
from gcs.app.orders import Collaborators, Operations, attach_operator
from gcs.control.controller import ControlParams
from gcs.fleet.station import Station, StationSettings
from models.world.geo import Home


def make_estimator(cfg: GcsConfig) -> Any:
    """The estimator the GCS flies with, warmed up: its first update loads torch and the GCN
    weights (seconds), which must not happen inside the loop while vehicles wait.

    The loss tracker and, where vehicles' radios send RADIO_STATUS, the interference estimate
    (``models.estimator.interference``) combined: a jammer both place keeps the larger zone;
    with no RADIO_STATUS from any vehicle it is exactly the tracker."""
    import numpy as np

    from models.estimator.interference import CombinedEstimator, InterferenceEstimator, InterferenceParams
    from models.estimator.snapshot import Snapshot
    from models.estimator.tracker import Tracker

    r = cfg.radio
    tracker = Tracker(p_tau=cfg.p_tau, k=cfg.k, comm_range_m=cfg.comm_range_m, max_jammers=cfg.max_jammers)
    est = CombinedEstimator(tracker, InterferenceEstimator(InterferenceParams(
        noise_floor_dbm=r.noise_floor_dbm, fail_sinr_prior_db=r.fail_sinr_prior_db, margin_db=r.margin_db,
        cliff_db=r.cliff_db, p_tau=cfg.p_tau)))
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    est.update(Snapshot(pos, np.zeros_like(pos), np.array([0.01, 0.02, 0.0]), np.zeros(3),
                        cfg.comm_range_m, cfg.p_tau, cfg.k, 100, 0.0))
    est.reset()
    return est


def control_params(cfg: GcsConfig) -> ControlParams:
    """What the controller needs from the config, as plain values."""
    c = cfg
    return ControlParams(
        target=(c.target.x, c.target.y), formation=c.formation, spacing_m=c.spacing_m,
        comm_range_m=c.comm_range_m, avoidance=c.avoidance, margin_m=c.margin_m * c.margin,
        sigma_margin=c.sigma_margin * c.margin, plan_pad_m=ControlParams.plan_pad_m * c.margin,
        geofence=c.geofence, p_tau=c.p_tau, swarm_size=c.swarm_size, blind_speed_mps=c.radio.blind_speed_mps,
    )


def make_station(cfg: GcsConfig, estimator: Any = None, log: Callable[[str], None] | None = None) -> Station:
    """The sans-IO station (and its controller) for ``cfg``."""
    c = cfg
    settings = StationSettings(
        home=Home(c.home.lat, c.home.lon, c.home.alt_m), alt_m=c.home.alt_m, altitude_layers=c.altitude_layers,
        layer_m=c.layer_m, source_system=c.source_system,
        telemetry_hz=c.telemetry_hz, heartbeat_timeout_s=c.heartbeat_timeout_s, discovery_s=c.discovery_s,
        vehicles=c.vehicles, swarm_size=c.swarm_size, comm_range_m=c.comm_range_m, p_tau=c.p_tau, k=c.k,
        speed_mps=c.speed_mps, command_speed=c.command_speed)
    return Station(settings, control_params(cfg), estimator, log)


def operations_for(station: Station, cfg: GcsConfig) -> Operations:
    """Operator commands acting on ``station``'s parts (the controller's orders are handed
    to it between ticks: the service polls the operator only then)."""
    return Operations(Collaborators(
        swarm=station.swarm, modes=station.modes, uploader=station.uploader, orders=station.controller,
        flying=station.flying, started=lambda: station.started, reached=lambda: station.reached,
        geofence=cfg.geofence, formation=cfg.formation, spacing_m=cfg.spacing_m))


def daemon_sinks(cfg: GcsConfig) -> list[Any]:
    """Zenoh fan-out and the .tlog, as configured; one that fails to open closes the others."""
    sinks: list[Any] = []
    try:
        _open_sinks(cfg, sinks)
    except BaseException:
        for s in sinks:
            s.close()
        raise
    return sinks


def _open_sinks(cfg: GcsConfig, sinks: list[Any]) -> None:
    if cfg.zenoh.enabled:
        from gcs.edge.fanout import ZenohSink

        # ZenohSink takes one listen and one connect endpoint; two peers behind one router
        # hear nothing of each other, so the configured mode (client) matters.
        sinks.append(ZenohSink(swarm=cfg.swarm, listen=cfg.zenoh.listen[0] if cfg.zenoh.listen else None,
                               connect=cfg.zenoh.connect[0] if cfg.zenoh.connect else None,
                               mode=cfg.zenoh.mode, multicast_scouting=cfg.zenoh.multicast_scouting))
    if cfg.tlog:
        from gcs.edge.tlog import TlogSink

        sinks.append(TlogSink(cfg.tlog))


def _service(cfg: GcsConfig, sinks: list[Any], say: Callable[[str], None]) -> Any:
    """The daemon's service: station, peers and operator channel joined to ``sinks``."""
    from gcs.app.service import Service

    station = make_station(cfg, make_estimator(cfg), say)
    session = getattr(sinks[0], "session", None) if sinks else None
    peers = operator = None
    if cfg.swarm_size is not None and session is not None:
        from gcs.edge.peers import PeerVehicles

        peers = PeerVehicles(session, cfg.swarm, lambda: set(station.swarm.vehicles))
        say(f"one part of a swarm of {cfg.swarm_size}: other parts' vehicles heard on zenoh")
    if session is not None:
        operator = attach_operator(operations_for(station, cfg), session, cfg, say)  # None when switched off
    return Service(cfg, sinks, log=say, station=station, peers=peers, operator=operator)


# The daemon's status line comes this often (wall s).
STATUS_PERIOD_S = 10.0


def run_daemon(cfg: GcsConfig, quiet: bool = False, say: Callable[[str], None] | None = None,
               summary: Callable[[dict[str, Any]], None] | None = None) -> int:
    """``antijam gcs``: run until SIGINT/SIGTERM, then close links and sinks cleanly.

    ``say`` takes each event line (alerts, plans, uploads, losses, recoveries) and a status
    line every ``STATUS_PERIOD_S``; ``summary`` the exit summary."""
    import signal
    import time

    stop = threading.Event()

    def _stop(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    if say is None:
        say = (lambda s: None) if quiet else (lambda s: print(f"antijam gcs: {s}", flush=True))
    sinks = daemon_sinks(cfg)
    try:  # a start that fails closes what it opened (a zenoh session left open hangs the exit)
        svc = _service(cfg, sinks, say)
    except BaseException:
        for s in sinks:
            s.close()
        raise
    try:
        svc.open()
    except BaseException:
        svc.close()
        raise
    say(f"listening on {len(cfg.endpoints)} endpoint(s): {', '.join(e.label for e in cfg.endpoints)}")
    next_status = time.monotonic() + STATUS_PERIOD_S
    try:
        while not stop.is_set():
            svc.step()
            if time.monotonic() >= next_status:
                next_status += STATUS_PERIOD_S
                say(svc.status_line())
    finally:
        svc.close()
        (summary or (lambda d: print(json.dumps({"summary": d}), flush=True)))(svc.summary())
    return 0
