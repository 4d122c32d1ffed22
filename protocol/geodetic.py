"""Geodetic positions around an origin: the local plane (x north, y east, z down, in metres) to
latitude, longitude and altitude and back.

The method is PX4's map projection (PX4-Autopilot src/lib/geo, `MapProjection::project` and
`reproject`): the azimuthal equidistant projection on a sphere of radius 6,371,000 m, with the
origin at its centre, so a vehicle of ours and a PX4 autopilot given the same origin put every
local position at the same latitude and longitude. Altitude is the origin's minus z (metres
above mean sea level), as PX4 reports it.

Against the exact geodesics of the WGS-84 ellipsoid the sphere's scale is off by 0.3 % at the
default origin (a point 5 km away lands up to 14.7 m from where it should) and by at most 0.56 %
anywhere (27.9 m at 5 km on the equator): docs/processes.md#geodetic-positions, measured by
tests/test_geodetic.py. Distances within a swarm are off by the same fraction (3 cm in 10 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from protocol.errors import InputError

EARTH_RADIUS_M = 6_371_000.0
"""PX4's CONSTANTS_RADIUS_OF_EARTH."""
DEGREES_E7 = 1e7
"""MAVLink's integer latitudes and longitudes are in 1e-7 degrees."""
MM = 1000.0
"""MAVLink's integer altitudes are in millimetres."""
MAX_ALTITUDE_M = 2_000_000.0
"""An int32 of millimetres holds altitudes up to 2,147 km: an origin beyond could not be sent."""


@dataclass(frozen=True)
class Origin:
    """The geodetic point at local (0, 0, 0): latitude and longitude in degrees (WGS-84),
    altitude in metres above mean sea level."""

    latitude: float
    longitude: float
    altitude: float = 0.0

    def __post_init__(self) -> None:
        values = (self.latitude, self.longitude, self.altitude)
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"origin must be finite, got {values}")
        if not -90.0 <= self.latitude <= 90.0:
            raise InputError(f"origin latitude must be in [-90, 90], got {self.latitude}")
        if not -180.0 <= self.longitude <= 180.0:
            raise InputError(f"origin longitude must be in [-180, 180], got {self.longitude}")
        if not abs(self.altitude) <= MAX_ALTITUDE_M:
            raise InputError(f"origin altitude must be within 2000 km, got {self.altitude}")


DEFAULT_ORIGIN = Origin(47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich), so tools show the swarm at a familiar place."""


def parse_origin(text: str) -> Origin:
    """An "LAT,LON[,ALT]" value as an Origin (InputError naming the problem)."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        raise InputError(f"expected LAT,LON[,ALT], got {text!r}") from None
    if len(values) not in (2, 3):
        raise InputError(f"expected LAT,LON[,ALT], got {text!r}")
    return Origin(*values)


def to_geodetic(
    origin: Origin, north: np.ndarray | float, east: np.ndarray | float, down=0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Latitude and longitude (degrees, longitude in [-180, 180)) and altitude (metres above
    mean sea level) of local positions."""
    x = np.asarray(north, dtype=float) / EARTH_RADIUS_M
    y = np.asarray(east, dtype=float) / EARTH_RADIUS_M
    c = np.hypot(x, y)
    sin_c_over_c = np.sinc(c / np.pi)
    sin0, cos0 = _sin_cos(origin.latitude)
    latitude = np.arcsin(np.cos(c) * sin0 + x * sin_c_over_c * cos0)
    # PX4's atan2 arguments divided by c > 0, which keeps the angle and is defined at c = 0.
    d_lon = np.arctan2(y * sin_c_over_c, cos0 * np.cos(c) - x * sin0 * sin_c_over_c)
    longitude = (origin.longitude + np.degrees(d_lon) + 180.0) % 360.0 - 180.0
    return np.degrees(latitude), longitude, origin.altitude - np.asarray(down, dtype=float)


def to_local(
    origin: Origin, latitude: np.ndarray | float, longitude: np.ndarray | float, altitude=None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local north, east and down (metres) of geodetic positions; down is 0 without altitude."""
    sin0, cos0 = _sin_cos(origin.latitude)
    sin_lat, cos_lat = _sin_cos(latitude)
    d_lon = np.radians(np.asarray(longitude, dtype=float) - origin.longitude)
    c = np.arccos(np.clip(sin0 * sin_lat + cos0 * cos_lat * np.cos(d_lon), -1.0, 1.0))
    k = EARTH_RADIUS_M / np.sinc(c / np.pi)
    north = k * (cos0 * sin_lat - sin0 * cos_lat * np.cos(d_lon))
    east = k * cos_lat * np.sin(d_lon)
    down = np.zeros_like(north) if altitude is None else origin.altitude - np.asarray(altitude)
    return north, east, down


def _sin_cos(degrees: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    radians = np.radians(np.asarray(degrees, dtype=float))
    return np.sin(radians), np.cos(radians)
