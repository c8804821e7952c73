"""The swarm: every vehicle the GCS has heard, by system id, and its snapshot for the estimator.

Messages from any link are routed here by their source system id (component 1, the
autopilot; other components such as radios or cameras are ignored as vehicles). The
snapshot is what ``models.estimator.snapshot.Snapshot`` needs: live vehicles with a position,
in sysid order.

Another ground station heartbeating on the links (QGroundControl, Mission Planner,
another GCS of ours) is alerted once, and loudly when it uses this GCS's own identity
(``own``: sysid, component; 255/190 is QGroundControl's default too): mission requests
and ACKs meant for one of the two then cannot be told apart (issue 13).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from gcs.fleet.radio import RADIO_COMPONENT
from gcs.fleet.vehicle import Vehicle
from models.world.geo import Home
from models.estimator.snapshot import Snapshot

# Messages from these components describe a vehicle (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPONENTS = {1}
# Sysids a ground station or router uses for itself, never vehicles.
GCS_SYSIDS = {0, 255}
MAV_TYPE_GCS = 6


class Swarm:
    """All vehicles by sysid, plus the swarm's clock (vehicle seconds)."""

    def __init__(self, home: Home, comm_range_m: float = 20.0, p_tau: float = 0.5, k: float = 1.0,
                 own: tuple[int, int] = (255, 190)) -> None:
        self.home = home
        self.own = own
        self.other_gcs: dict[tuple[int, int], str] = {}  # (sysid, comp) of another ground station -> alert
        self.comm_range_m = comm_range_m
        self.p_tau = p_tau
        self.k = k
        self.vehicles: dict[int, Vehicle] = {}
        self.ignored_frames = 0

    def handle(self, msg: Any, link: str, wall_s: float) -> Vehicle | None:
        """Route one decoded message to its vehicle (created on first sight); None if not a vehicle's."""
        sysid, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_type() == "HEARTBEAT" and getattr(msg, "type", None) == MAV_TYPE_GCS:
            self._another_gcs(sysid, comp, link)
        if comp == RADIO_COMPONENT and msg.get_type() == "RADIO_STATUS":
            return self._radio_frame(msg, link, wall_s)
        if sysid in GCS_SYSIDS or comp not in AUTOPILOT_COMPONENTS or msg.get_type() == "BAD_DATA":
            self.ignored_frames += 1
            return None
        v = self.vehicles.get(sysid)
        if v is None:
            if msg.get_type() != "HEARTBEAT":
                return None  # a vehicle exists once it has said what it is
            if getattr(msg, "type", None) == MAV_TYPE_GCS:  # another ground station
                return None
            v = self.vehicles[sysid] = Vehicle(sysid, self.home, comp)
        v.handle(msg, link, wall_s)
        return v

    def _radio_frame(self, msg: Any, link: str, wall_s: float) -> Vehicle | None:
        """A telemetry radio's own RADIO_STATUS (gcs.fleet.radio): the vehicle of a link that carries one."""
        on = [v for v in self.vehicles.values() if v.primary == link]
        if len(on) != 1:
            self.ignored_frames += 1
            return None
        on[0]._on_radio_status(msg, on[0].sources[link], wall_s)
        return on[0]

    @property
    def t_s(self) -> float:
        """The swarm clock: the newest vehicle time heard (s)."""
        return max((v.t_s for v in self.vehicles.values()), default=0.0)

    def live(self) -> list[Vehicle]:
        """Vehicles that are heard, have a position and no sysid conflict, by sysid."""
        return [v for _, v in sorted(self.vehicles.items()) if not v.lost and v.fix is not None and v.conflict is None]

    def snapshot(self) -> Snapshot:
        """The estimator's input for the live vehicles now."""
        live = self.live()
        pos = np.array([[v.fix.x, v.fix.y] for v in live], dtype=float).reshape(-1, 2)  # type: ignore[union-attr]
        vel = np.array([[v.fix.vx, v.fix.vy] for v in live], dtype=float).reshape(-1, 2)  # type: ignore[union-attr]
        # the binomial weight of every P: the reported JAM_N window (one for all, as before), or
        # with no vehicle reporting, the fewest frames any link-loss P was counted over (gcs.fleet.loss)
        reported = {v.window_packets for v in live if v.p_source == "reported"}
        counted = [n for v in live if v.p_source != "reported" and (n := v.p_packets)]
        window = (reported.pop() if len(reported) == 1 else None) if reported else (min(counted) if counted else None)
        radio = [v.radio for v in live]
        have = any(r is not None for r in radio)
        col = lambda f: np.array([(getattr(r, f) if r is not None and getattr(r, f) is not None else np.nan)  # noqa: E731
                                  for r in radio], dtype=float) if have else None
        return Snapshot(
            rssi_dbm=col("rssi_dbm"), noise_dbm=col("noise_dbm"), radio_t=col("t_s"),
            p_reported=np.array([v.p_source == "reported" for v in live], dtype=bool),
            p_t=np.array([v.reported_p_t_s if v.p_source == "reported" and v.reported_p_t_s is not None else np.nan
                          for v in live], dtype=float),
            positions=pos,
            velocities=vel,
            p=np.array([v.p for v in live], dtype=float),
            dpdt=np.array([v.dpdt for v in live], dtype=float),
            comm_range_m=self.comm_range_m,
            p_tau=self.p_tau,
            k=self.k,
            window_packets=window,
            t=self.t_s,
        )

    def _another_gcs(self, sysid: int, comp: int, link: str) -> None:
        if (sysid, comp) in self.other_gcs:
            return
        same = (sysid, comp) == self.own
        self.other_gcs[(sysid, comp)] = (
            f"another ground station (sysid {sysid}, component {comp}) heard on link {link}"
            + (": it uses this GCS's own identity, so mission requests and ACKs of the two cannot be told "
               "apart; give one of them another source_system" if same else ""))

    def alerts(self) -> list[str]:
        return list(self.other_gcs.values()) + [a for v in self.vehicles.values() for a in v.alerts]
