"""What a vehicle's telemetry radio measures, from RADIO_STATUS, sans-IO.

A SiK (3DR/RFD900) radio pair injects RADIO_STATUS into the MAVLink stream it carries
(docs/sources/radio-status.md): ``rssi``/``noise`` are the reporting radio's own, ``remrssi``/
``remnoise`` the far radio's, each in SiK units (``dBm ~= value / 1.9 - 127``, 0..254, 255
unknown). The GCS hears the GCS-side radio's report, so the ``rem*`` fields are what the
vehicle-side radio measures: the power in the channel while a packet from the GCS arrives
(signal + interference + noise) and between packets (interference + noise). A jammer
raises that noise long before packets die, which is what ``models.estimator.interference``
fits. Hostile input: a field that is not an integer in 0..254 is unknown; an RSSI below
the noise by more than the quantisation says nothing of the signal.

RADIO_STATUS is accepted unsigned even where signing is required (a radio cannot sign,
``gcs.protocol.signing``), so only frames on the vehicle's primary link are taken
(``gcs.fleet.vehicle``), and a radio's own frames (component ``RADIO_COMPONENT``) only on a
link that carries exactly one vehicle (``gcs.fleet.swarm``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

SIK_UNKNOWN = 255
RADIO_COMPONENT = 68  # MAV_COMP_ID_TELEMETRY_RADIO: SiK's frames come from sysid 51 ('3'), component 68 ('D')
SIK_SYSID = 51


def sik_dbm(value: Any) -> float | None:
    """A SiK RSSI/noise value in dBm (``value / 1.9 - 127``), None when unknown or malformed."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if not math.isfinite(value) or value != int(value) or not 0 <= value < SIK_UNKNOWN:
        return None
    return float(value) / 1.9 - 127.0


@dataclass(frozen=True)
class RadioReading:
    """One report of the vehicle-side radio: received power while receiving and between packets (dBm)."""

    t_s: float
    rssi_dbm: float | None
    noise_dbm: float | None

    @property
    def signal_dbm(self) -> float | None:
        """The GCS's signal alone: RSSI less the noise, in mW (None where it is lost in the noise)."""
        if self.rssi_dbm is None or self.noise_dbm is None:
            return self.rssi_dbm
        s = 10.0 ** (self.rssi_dbm / 10.0) - 10.0 ** (self.noise_dbm / 10.0)
        if s <= 10.0 ** ((self.noise_dbm - 10.0) / 10.0):  # under 10 dB below the noise: not measurable
            return None
        return 10.0 * math.log10(s)


def reading(msg: Any, t_s: float) -> RadioReading | None:
    """The vehicle side of one RADIO_STATUS (None when it says nothing)."""
    rssi, noise = sik_dbm(getattr(msg, "remrssi", None)), sik_dbm(getattr(msg, "remnoise", None))
    if rssi is None and noise is None:
        return None
    return RadioReading(t_s, rssi, noise)
