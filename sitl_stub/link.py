"""The jammer-degraded radio link of one vehicle, and how the vehicle measures it.

Every packet in either direction is lost with the vehicle's true disruption ``P``
(paper, Section II). Once the vehicle is jammed (``P > P_tau``) the link is dead for
the rest of the run: nothing goes out, nothing comes in. The vehicle's own measurement
of ``P`` (reported as NAMED_VALUE_FLOAT ``JAM_P``, docs/MAVLINK.md) uses the scenario's
radio noise model (``models.world.measurement.measure_p``).

All randomness is seeded from the scenario seed and the system id, so a run repeats.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from models.world.measurement import measure_p

# SiK radios report RSSI and noise as 0..254 (255: unknown)
RSSI_MAX = 254


@dataclass(frozen=True)
class RadioSettings:
    """How a vehicle measures P: ``kind`` (window / lognormal / exact) and its parameters."""

    kind: str = "window"
    window_packets: int = 100
    lognormal_sigma: float = 0.1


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

    def rssi(self, p: float) -> int:
        """A SiK-style RSSI (0..254) that falls as the jammer wins."""
        return int(round(RSSI_MAX * (1.0 - min(max(p, 0.0), 1.0)) * 0.8))

    def noise(self, p: float) -> int:
        """A SiK-style noise floor (0..254) that rises with the jammer."""
        return int(round(RSSI_MAX * min(max(p, 0.0), 1.0) * 0.8 + 20))

    def rx_share_lost(self) -> float:
        """Share of arriving datagrams lost so far (0 when none arrived)."""
        return self.rx_lost / self.rx_packets if self.rx_packets else 0.0
