"""Local metric frame (x east, y north, metres) around one home, and back to lat/lon.

A local tangent plane (equirectangular about home) is exact to centimetres over the
few kilometres a swarm mission spans, and needs no dependency.

Longitudes wrap both ways: a point 200 m east of a home at 179.999 E is at 179.9 W,
and ``to_local`` puts it 200 m east, not 40,000 km west (issue 13). Latitudes: a home
within ``MAX_ABS_LAT_DEG`` of the equator (85 N to 85 S); nearer the poles a metre east
is too many degrees of longitude for the plane (and for 1e-7 degree integers) to hold.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

# WGS-84 equatorial radius (m).
EARTH_RADIUS_M = 6_378_137.0
# The highest latitude a home may have (degrees, north or south).
MAX_ABS_LAT_DEG = 85.0


def wrap_lon(lon: float) -> float:
    """A longitude in [-180, 180) degrees."""
    return (lon + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class Home:
    """The origin of the local frame."""

    lat: float
    lon: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat) and abs(self.lat) <= MAX_ABS_LAT_DEG):
            raise ValueError(f"home latitude must be within {MAX_ABS_LAT_DEG:g} degrees of the equator, got {self.lat}")
        if not math.isfinite(self.lon):
            raise ValueError(f"home longitude must be finite, got {self.lon}")

    def to_local(self, lat: float, lon: float) -> tuple[float, float]:
        """(x east, y north) in metres of a point given in degrees."""
        y = math.radians(lat - self.lat) * EARTH_RADIUS_M
        x = math.radians(wrap_lon(lon - self.lon)) * EARTH_RADIUS_M * math.cos(math.radians(self.lat))
        return x, y

    def to_global(self, x: float, y: float) -> tuple[float, float]:
        """(lat, lon) in degrees of a local point in metres."""
        lat = self.lat + math.degrees(y / EARTH_RADIUS_M)
        lon = self.lon + math.degrees(x / (EARTH_RADIUS_M * math.cos(math.radians(self.lat))))
        return lat, wrap_lon(lon)
