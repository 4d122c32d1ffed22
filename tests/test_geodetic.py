"""Geodetic positions (protocol/geodetic.py): PX4's azimuthal equidistant projection on a sphere,
its round trip, known distances on that sphere, its error against the exact geodesics of the
WGS-84 ellipsoid (Karney's, from geographiclib) and the origin's validation; then what the
follower rule's vehicle reports of them (the plain autopilot's: test_autopilot.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geographiclib.geodesic import Geodesic
from harness import from_system, of_type, receive

from gcs.cli import main
from protocol.errors import InputError
from protocol.geodetic import (
    DEFAULT_ORIGIN,
    EARTH_RADIUS_M,
    Origin,
    parse_origin,
    to_geodetic,
    to_local,
)
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect
from protocol.messages import position_target
from vehicle_sim.vehicle import Vehicle, VehicleConfig

WGS84 = Geodesic.WGS84
ORIGINS = [
    DEFAULT_ORIGIN,
    Origin(0.0, 0.0),
    Origin(-33.9, 18.4, 12.0),
    Origin(60.0, -150.0),
    Origin(89.5, 179.9),
    Origin(-89.9, -179.95, -30.0),
]


def on_circle(radius: float, count: int = 360) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Azimuths (degrees from north) and local north, east of points `radius` from the origin."""
    azimuths = np.arange(count) * 360.0 / count
    angles = np.radians(azimuths)
    return azimuths, radius * np.cos(angles), radius * np.sin(angles)


def error_to_wgs84(origin: Origin, radius: float) -> float:
    """The largest distance (m) between where a local point `radius` from the origin is put and
    the exact point of the ellipsoid that far from the origin in that azimuth (what the
    azimuthal equidistant projection means on WGS-84)."""
    azimuths, north, east = on_circle(radius)
    latitudes, longitudes, _ = to_geodetic(origin, north, east)
    worst = 0.0
    for azimuth, lat, lon in zip(azimuths, latitudes, longitudes, strict=True):
        exact = WGS84.Direct(origin.latitude, origin.longitude, azimuth, radius)
        worst = max(worst, WGS84.Inverse(exact["lat2"], exact["lon2"], lat, lon)["s12"])
    return worst


@pytest.mark.parametrize("origin", ORIGINS)
def test_local_to_geodetic_and_back_is_exact_to_ten_micrometres_even_over_a_pole(origin):
    rng = np.random.default_rng(7)
    north, east, down = rng.uniform(-10_000.0, 10_000.0, (3, 1000))
    back = to_local(origin, *to_geodetic(origin, north, east, down))
    # arcsin near +-90 degrees costs digits: 2e-6 m by the poles, under 3e-9 m at mid latitudes
    np.testing.assert_allclose(back, (north, east, down), rtol=0, atol=1e-5)


@pytest.mark.parametrize("origin", ORIGINS)
def test_geodetic_to_local_and_back_is_exact_to_ten_micrometres(origin):
    rng = np.random.default_rng(8)
    north, east = rng.uniform(-5_000.0, 5_000.0, (2, 1000))
    latitude, longitude, _ = to_geodetic(origin, north, east)
    again = to_geodetic(origin, *to_local(origin, latitude, longitude)[:2])
    metres = WGS84.Inverse
    for lat, lon, lat2, lon2 in zip(latitude, longitude, again[0], again[1], strict=True):
        assert metres(lat, lon, lat2, lon2)["s12"] < 1e-5


@pytest.mark.parametrize("origin", ORIGINS)
def test_the_origin_is_local_zero_and_altitude_is_the_origins_minus_down(origin):
    latitude, longitude, altitude = to_geodetic(origin, 0.0, 0.0, -25.0)
    assert (latitude, longitude) == pytest.approx((origin.latitude, origin.longitude), abs=1e-12)
    assert altitude == origin.altitude + 25.0
    assert to_local(origin, origin.latitude, origin.longitude) == pytest.approx((0, 0, 0))
    assert to_local(origin, origin.latitude, origin.longitude, origin.altitude - 3.0)[2] == 3.0


def test_north_is_latitude_east_is_longitude_at_the_default_origin():
    latitude, longitude, _ = to_geodetic(DEFAULT_ORIGIN, np.array([100.0, 0.0]), [0.0, 100.0])
    assert latitude[0] > DEFAULT_ORIGIN.latitude and longitude[0] == pytest.approx(8.545594)
    assert longitude[1] > DEFAULT_ORIGIN.longitude and latitude[1] == pytest.approx(47.397742)


def test_distances_from_the_origin_are_kept_on_the_sphere():
    # Azimuthal equidistant: a degree of latitude is R pi / 180 along any meridian, and every
    # point is its great-circle (haversine) distance from the origin, in its azimuth.
    degree = EARTH_RADIUS_M * math.pi / 180.0
    north, east, _ = to_local(DEFAULT_ORIGIN, DEFAULT_ORIGIN.latitude + 1.0, 8.545594)
    assert (north, east) == pytest.approx((degree, 0.0), abs=1e-6)
    azimuths, north, east = on_circle(5_000.0, 36)
    latitude, longitude, _ = to_geodetic(DEFAULT_ORIGIN, north, east)
    lat0, lon0 = np.radians(DEFAULT_ORIGIN.latitude), np.radians(DEFAULT_ORIGIN.longitude)
    lat, lon = np.radians(latitude), np.radians(longitude)
    haversine = (
        np.sin((lat - lat0) / 2) ** 2 + np.cos(lat0) * np.cos(lat) * np.sin((lon - lon0) / 2) ** 2
    )
    distance = 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(haversine))
    np.testing.assert_allclose(distance, 5_000.0, atol=1e-6)
    bearing = np.degrees(
        np.arctan2(
            np.sin(lon - lon0) * np.cos(lat),
            np.cos(lat0) * np.sin(lat) - np.sin(lat0) * np.cos(lat) * np.cos(lon - lon0),
        )
    )
    np.testing.assert_allclose((bearing - azimuths + 180.0) % 360.0 - 180.0, 0.0, atol=1e-9)


@pytest.mark.parametrize(
    ("origin", "metres_at_5_km"),
    [(DEFAULT_ORIGIN, 14.704), (Origin(0.0, 0.0), 27.908), (Origin(60.0, 10.0), 18.215)],
)
def test_error_against_wgs84_is_the_spheres_scale_as_documented(origin, metres_at_5_km):
    # The figures of docs/processes.md#geodetic-positions: a scale error, so linear in distance.
    assert error_to_wgs84(origin, 5_000.0) == pytest.approx(metres_at_5_km, abs=1e-3)
    assert error_to_wgs84(origin, 500.0) == pytest.approx(metres_at_5_km / 10, rel=1e-3)


@pytest.mark.parametrize("latitude", [-89.0, -60.0, -30.0, 0.0, 15.0, 45.0, 75.0, 90.0])
def test_error_against_wgs84_is_at_most_0_56_percent_anywhere(latitude):
    assert error_to_wgs84(Origin(latitude, 100.0), 5_000.0) < 0.0056 * 5_000.0


def test_longitudes_wrap_at_the_antimeridian():
    origin = Origin(10.0, 179.99)
    latitude, longitude, _ = to_geodetic(origin, 0.0, 5_000.0)
    assert -180.0 <= longitude < -179.9
    north, east, _ = to_local(origin, latitude, longitude)
    assert (north, east) == pytest.approx((0.0, 5_000.0), abs=1e-6)


def test_an_origin_is_parsed_with_or_without_altitude():
    assert parse_origin("47.4,8.5") == Origin(47.4, 8.5, 0.0)
    assert parse_origin("-33.9,18.4,12.5") == Origin(-33.9, 18.4, 12.5)
    assert parse_origin("90,-180") == Origin(90.0, -180.0)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("91,0", "origin latitude must be in [-90, 90], got 91.0"),
        ("-90.5,0", "origin latitude must be in [-90, 90], got -90.5"),
        ("0,180.5", "origin longitude must be in [-180, 180], got 180.5"),
        ("nan,0", "origin must be finite"),
        ("0,0,inf", "origin must be finite"),
        ("0,0,3e6", "origin altitude must be within 2000 km, got 3000000.0"),
        ("47", "expected LAT,LON[,ALT], got '47'"),
        ("1,2,3,4", "expected LAT,LON[,ALT], got '1,2,3,4'"),
        ("north,east", "expected LAT,LON[,ALT], got 'north,east'"),
    ],
)
def test_an_origin_out_of_range_or_malformed_is_refused_naming_the_problem(text, problem):
    with pytest.raises(InputError, match="^" + problem.replace("[", r"\[").replace("(", r"\(")):
        parse_origin(text)


@pytest.mark.parametrize("plain", [[], ["--plain"]])
def test_the_vehicle_refuses_an_origin_out_of_range_in_one_line(plain, capsys):
    with pytest.raises(SystemExit) as exit_:  # argparse's own error
        main(["vehicle", "--sysid=1", "--origin=91,8.5", *plain])
    assert exit_.value.code == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith("formation vehicle: error: argument --origin: origin latitude")


# -- what the follower rule's vehicle reports ----------------------------------------------------

START = (10.0, 20.0)
CAPE_TOWN = Origin(-33.9, 18.4, 12.0)


def e7(degrees) -> int:
    return round(float(degrees) * 1e7)


def expected(origin: Origin, north: float, east: float) -> tuple[int, int, int]:
    """GLOBAL_POSITION_INT's lat, lon (1e-7 degrees) and alt (mm) of a local position."""
    latitude, longitude, altitude = to_geodetic(origin, north, east)
    return e7(latitude), e7(longitude), round(float(altitude) * 1000)


@pytest.mark.parametrize("origin", [DEFAULT_ORIGIN, CAPE_TOWN])
def test_the_vehicle_reports_its_position_home_and_origin_geodetic(origin):
    vehicle = Vehicle(VehicleConfig(sysid=2, start=START, origin=origin), 0.0)
    position = from_system(vehicle.global_position(2.5), 2)
    assert (position.lat, position.lon, position.alt) == expected(origin, *START)
    assert (position.relative_alt, position.time_boot_ms) == (0, 2500)
    assert position.hdg == 2**16 - 1  # no heading: it has none
    gps = from_system(vehicle.gps_raw(2.5), 2)
    assert (gps.lat, gps.lon, gps.alt) == expected(origin, *START)
    assert (gps.fix_type, gps.satellites_visible, gps.vel) == (dialect.GPS_FIX_TYPE_3D_FIX, 10, 0)
    home = from_system(vehicle.home(2.5), 2)
    assert (home.latitude, home.longitude, home.altitude) == expected(origin, *START)
    assert (home.x, home.y) == START
    zero = from_system(vehicle.global_origin(2.5), 2)
    assert (zero.latitude, zero.longitude, zero.altitude) == expected(origin, 0.0, 0.0)


def test_the_vehicles_geodetic_position_follows_it_within_the_resolution_of_mavlink():
    vehicle = Vehicle(VehicleConfig(sysid=2, start=START, slot_rate=4.0), 0.0)
    arm_disarm = dialect.MAV_CMD_COMPONENT_ARM_DISARM
    arm = dialect.MAVLink_command_long_message(2, 1, arm_disarm, 0, 1, 0, 0, 0, 0, 0, 0)
    for order in (arm, position_target(2, 200.0, -150.0)):
        vehicle.receive(from_system(order, GCS_SYSID, GCS_COMPID), 0.0)
    for k in range(20):
        vehicle.decide(k * 0.25)
    position = from_system(vehicle.global_position(5.0), 2)
    north, east, _ = to_local(DEFAULT_ORIGIN, position.lat / 1e7, position.lon / 1e7)
    assert tuple(vehicle.position) != START
    np.testing.assert_allclose((north, east), vehicle.position, atol=0.012)  # 1e-7 deg: 1.1 cm
    speed = np.hypot(position.vx, position.vy) / 100
    assert speed == pytest.approx(np.hypot(*vehicle.velocity), abs=0.01) and speed > 0


def test_a_served_vehicle_sends_its_geodetic_telemetry_over_udp(fleet, hub):
    [vehicle] = fleet([VehicleConfig(sysid=4, start=START, origin=CAPE_TOWN)], hub.port)
    kinds = ("GLOBAL_POSITION_INT", "GPS_RAW_INT", "HOME_POSITION")
    got = receive(hub, lambda g: all(len(of_type(g, k)) >= 2 for k in kinds))
    for kind in kinds:
        message = of_type(got, kind)[-1]
        fields = (
            ("lat", "lon", "alt")
            if kind != "HOME_POSITION"
            else ("latitude", "longitude", "altitude")
        )
        assert tuple(getattr(message, f) for f in fields) == expected(CAPE_TOWN, *START), kind
    # GLOBAL_POSITION_INT goes with every LOCAL_POSITION_NED, at the telemetry rate
    local, geodetic = (len(of_type(got, k)) for k in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"))
    assert abs(local - geodetic) <= 1 and geodetic > len(of_type(got, "GPS_RAW_INT"))
