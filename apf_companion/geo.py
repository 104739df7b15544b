"""Geodetic <-> local NED conversions about an origin (pure).

A local tangent plane with the equirectangular approximation: exact enough over the few
kilometres a companion's vehicles share (error below 0.1 % of the distance under 10 km).
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_371_000.0  # mean Earth radius, m

Geodetic = tuple[float, float, float]  # latitude deg, longitude deg, altitude m (AMSL)


def ned_to_global(origin: Geodetic, position_ned: tuple[float, float, float]) -> Geodetic:
    """(lat_deg, lon_deg, alt_m) of a local NED position about ``origin``."""
    lat0, lon0, alt0 = origin
    north, east, down = position_ned
    lat = lat0 + math.degrees(north / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - down


def global_to_ned(origin: Geodetic, point: Geodetic) -> tuple[float, float, float]:
    """The local NED position of a geodetic ``point`` about ``origin`` (inverse of the above)."""
    lat0, lon0, alt0 = origin
    lat, lon, alt = point
    north = math.radians(lat - lat0) * EARTH_RADIUS_M
    east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return north, east, alt0 - alt
