"""Local metric frame (x east, y north, metres) around one home, and back to lat/lon.

A local tangent plane (equirectangular about home) is exact to centimetres over the
few kilometres a swarm mission spans, and needs no dependency.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# WGS-84 equatorial radius (m).
EARTH_RADIUS_M = 6_378_137.0


@dataclass(frozen=True)
class Home:
    """The origin of the local frame."""

    lat: float
    lon: float
    alt_m: float = 0.0

    def to_local(self, lat: float, lon: float) -> tuple[float, float]:
        """(x east, y north) in metres of a point given in degrees."""
        y = math.radians(lat - self.lat) * EARTH_RADIUS_M
        x = math.radians(lon - self.lon) * EARTH_RADIUS_M * math.cos(math.radians(self.lat))
        return x, y

    def to_global(self, x: float, y: float) -> tuple[float, float]:
        """(lat, lon) in degrees of a local point in metres."""
        lat = self.lat + math.degrees(y / EARTH_RADIUS_M)
        lon = self.lon + math.degrees(x / (EARTH_RADIUS_M * math.cos(math.radians(self.lat))))
        return lat, lon
