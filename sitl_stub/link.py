"""The jammer-degraded radio link of one vehicle, and how the vehicle measures it.

Every packet in either direction is lost with the vehicle's true disruption ``P``
(paper, Section II). Once the vehicle is jammed (``P > P_tau``) the link is dead for
the rest of the run: nothing goes out, nothing comes in. The vehicle's own measurement
of ``P`` (reported as NAMED_VALUE_FLOAT ``JAM_P``, docs/MAVLINK.md) uses the scenario's
radio noise model (``models.world.measurement.measure_p``).

RADIO_STATUS (``radio_levels``, ``JammedLink.radio_report``) reports what a SiK telemetry
radio pair would measure (docs/sources/radio-status.md): ``rem*`` the vehicle-side radio,
the others the GCS-side radio that injects the message. RSSI is the power in the channel
while a packet is received (signal + interference + noise), noise the power between packets
(interference + noise), both in SiK units (``dBm ~= value / 1.9 - 127``, 0..254, 255 unknown)
with ``RADIO_SIGMA_DB`` of measurement noise. In a ``sinr`` world the powers are the field's
(the GCS link budget, each jammer's received power with its shadowing, the noise floor). A
``paper`` world has no radio physics (its loss ``k A**r`` is a law of distance alone); its
radio equivalent is a point jammer at its position, received over the scenario link's
log-distance law (exponent ``n``, no shadowing), with the power that puts the link's 50 %-loss
SINR (``mid_db``, with the GCS signal it has at the jammer) exactly on the paper's ``r_tau``
contour. The packet loss stays the paper's; the noise rises towards the jammer as a real one's
would and reaches the failure SINR where the paper's loss reaches ``P_tau``. (Matching the
noise to ``k A**r`` everywhere was the first choice: it needs interference rising by only 0.05
dB/m, a path-loss exponent of ~0.9 that no radio path has, and the interference fit was lost.)

All randomness is seeded from the scenario seed and the system id, so a run repeats.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from models.world import sinr
from models.world.measurement import measure_p
from models.world.sinr import LinkBudget, interference_mw

# SiK radios report RSSI and noise as 0..254 (255: unknown)
RSSI_MAX = 254
SIK_UNKNOWN = 255
RADIO_SIGMA_DB = 1.0  # measurement noise of one RSSI or noise reading (dB, before SiK's quantisation)


def sik_units(dbm: float) -> int:
    """dBm as a SiK radio reports it: ``(dBm + 127) * 1.9``, rounded, within 0..254."""
    if not math.isfinite(dbm):
        return SIK_UNKNOWN
    return int(min(max(round((dbm + 127.0) * 1.9), 0), RSSI_MAX))


def _mw(dbm: float) -> float:
    return 10.0 ** (dbm / 10.0)


def radio_levels(law: Any, link: LinkBudget, xy: tuple[float, float],
                 i_gcs_mw: float | None = None) -> tuple[float, float, float, float]:
    """True (vehicle rssi, vehicle noise, GCS rssi, GCS noise) in dBm for a vehicle at ``xy``:
    both radios transmit ``link.tx_dbm`` over the same path (module doc); ``i_gcs_mw``: the
    jammers' power at the GCS where already known (they and the GCS stand still)."""
    floor = _mw(link.noise_dbm)
    s = _mw(float(sinr.gcs_dbm(np.asarray(xy, dtype=float), link)))
    i_veh = interference_mw(law, link, xy)
    i_gcs = interference_mw(law, link, (link.gcs_x, link.gcs_y)) if i_gcs_mw is None else i_gcs_mw
    db = lambda mw: 10.0 * math.log10(mw)  # noqa: E731
    return db(s + i_veh + floor), db(i_veh + floor), db(s + i_gcs + floor), db(i_gcs + floor)


@dataclass(frozen=True)
class RadioSettings:
    """How a vehicle measures P: ``kind`` (window / lognormal / exact) and its parameters."""

    kind: str = "window"
    window_packets: int = 100
    lognormal_sigma: float = 0.1
    link: LinkBudget = field(default_factory=LinkBudget)  # the radio's link budget (RADIO_STATUS)


@dataclass
class JammedLink:
    """One vehicle's radio: packet loss draws, counters, the measurement of P."""

    seed: int
    sysid: int
    radio: RadioSettings = field(default_factory=RadioSettings)
    dead: bool = False
    tx_packets: int = 0  # packets the vehicle handed to its radio
    tx_lost: int = 0
    rx_packets: int = 0  # datagrams that reached the radio
    rx_lost: int = 0

    def __post_init__(self) -> None:
        self._loss_rng = np.random.default_rng([self.seed, self.sysid, 0])
        self._meas_rng = np.random.default_rng([self.seed, self.sysid, 1])
        self._radio_rng = np.random.default_rng([self.seed, self.sysid, 2])
        self._gcs_i: tuple[Any, float] | None = None  # (world, jammers' power at the GCS in mW)

    def passes_out(self, p: float) -> bool:
        """Whether a packet the vehicle sends now survives the link (disruption ``p``)."""
        survived, self.tx_packets, self.tx_lost = self._draw(p, self.tx_packets, self.tx_lost)
        return survived

    def passes_in(self, p: float) -> bool:
        """Whether a datagram arriving now survives the link (disruption ``p``)."""
        survived, self.rx_packets, self.rx_lost = self._draw(p, self.rx_packets, self.rx_lost)
        return survived

    def _draw(self, p: float, packets: int, lost: int) -> tuple[bool, int, int]:
        """Whether one packet survives, and a direction's counters after it: a dead radio
        passes and counts nothing; both directions draw from one stream, so a seed
        replays a run's losses."""
        if self.dead:
            return False, packets, lost
        gone = bool(self._loss_rng.random() < p)
        return not gone, packets + 1, lost + gone

    def measure(self, p_true: float) -> float:
        """One measurement of P as the vehicle's radio makes it."""
        r = self.radio
        m = measure_p(p_true, self._meas_rng, kind=r.kind, window_packets=r.window_packets, lognormal_sigma=r.lognormal_sigma)
        return float(m)

    def window_packets(self) -> int:
        """Packets per measurement window (0 where the measurement is not a window)."""
        return self.radio.window_packets if self.radio.kind == "window" else 0

    def radio_report(self, law: Any, xy: tuple[float, float]) -> tuple[int, int, int, int]:
        """(rssi, remrssi, noise, remnoise) in SiK units as the GCS-side radio reports them for
        a vehicle at ``xy``: measured with ``RADIO_SIGMA_DB`` of noise, then quantised."""
        if self._gcs_i is None or self._gcs_i[0] is not law:
            self._gcs_i = (law, interference_mw(law, self.radio.link, (self.radio.link.gcs_x, self.radio.link.gcs_y)))
        v_rssi, v_noise, g_rssi, g_noise = radio_levels(law, self.radio.link, xy, self._gcs_i[1])
        e = self._radio_rng.normal(0.0, RADIO_SIGMA_DB, 4)
        return (sik_units(g_rssi + e[0]), sik_units(v_rssi + e[1]), sik_units(g_noise + e[2]),
                sik_units(v_noise + e[3]))

    def rx_share_lost(self) -> float:
        """Share of arriving datagrams lost so far (0 when none arrived)."""
        return self.rx_lost / self.rx_packets if self.rx_packets else 0.0
