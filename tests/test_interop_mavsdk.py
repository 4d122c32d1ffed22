"""MAVSDK-Python 4.x (the in-process MAVSDK library, a GCS we did not write) with our vehicles:
it discovers the vehicle, reads its position (local and geodetic), arms it and moves it with
offboard position setpoints (which it streams at 20 Hz with type_mask 2552); a plain vehicle
(`formation vehicle --plain`, PX4's rules) it also switches to OFFBOARD and back to HOLD, and
moves with geodetic setpoints."""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator

import pytest
from harness import TIMEOUT_S, free_port, vehicle_args

from protocol.geodetic import DEFAULT_ORIGIN, to_geodetic, to_local

mavsdk = pytest.importorskip("mavsdk", minversion="4", reason="MAVSDK-Python 4.x not installed")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, PositionGlobalYaw, PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, Telemetry  # noqa: E402

START = (10.0, 20.0)
GOAL = (45.0, -15.0)

pytestmark = pytest.mark.process


def wait_position(telemetry: Telemetry, x: float, y: float, within: float) -> tuple:
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        position = telemetry.position_velocity_ned().position
        here = (position.north_m, position.east_m)
        if math.hypot(here[0] - x, here[1] - y) <= within:
            return here
        assert time.monotonic() < deadline, f"still at {here}"
        time.sleep(0.05)


def wait_until(condition, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.05)


def geodetic_position(telemetry: Telemetry) -> tuple[float, float, float]:
    """Where telemetry.position() (GLOBAL_POSITION_INT) puts the vehicle: local north, east (m)
    around the default origin, and its altitude above mean sea level."""
    position = telemetry.position()
    north, east, _ = to_local(DEFAULT_ORIGIN, position.latitude_deg, position.longitude_deg)
    return float(north), float(east), position.absolute_altitude_m


@contextlib.contextmanager
def connected(spawn, sysid: int, *options: str) -> Iterator[tuple]:
    """MAVSDK listening on a free port, the vehicle process started with options, the system
    MAVSDK discovered; MAVSDK is destroyed at the end."""
    port = free_port()
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        vehicle = spawn(*vehicle_args(sysid, port, f"--start={START[0]},{START[1]}", *options))
        system = sdk.first_autopilot(TIMEOUT_S)
        assert system is not None and system.get_system_id() == sysid
        yield system, vehicle
    finally:
        sdk.destroy()


def at_start_around_the_origin(telemetry: Telemetry) -> None:
    """Wait until telemetry.position() puts the vehicle at START around the default origin (to
    the 1.1 cm of 1e-7 degrees), at the origin's altitude."""
    wait_until(
        lambda: math.dist(geodetic_position(telemetry)[:2], START) < 0.02,
        f"telemetry.position() not at {START} around the origin",
    )
    assert geodetic_position(telemetry)[2] == pytest.approx(DEFAULT_ORIGIN.altitude)


def test_mavsdk_discovers_reads_arms_and_moves_the_vehicle(spawn):
    # MAVSDK is system 245, inside the vehicles' ids: the vehicle knows it for a ground station
    # by its HEARTBEAT, so its failsafe (hold after 1 s without a GCS, land 1 s later) stays away.
    failsafe = ("--gcs-timeout=1", "--land-after=1")
    with connected(spawn, 4, "--slot-rate=20", *failsafe) as (system, vehicle):
        telemetry = Telemetry(system)
        wait_position(telemetry, *START, within=1e-3)
        at_start_around_the_origin(telemetry)
        Action(system).arm()
        offboard = Offboard(system)
        offboard.set_position_ned(PositionNedYaw(GOAL[0], GOAL[1], 0.0, 90.0))
        offboard.start()
        wait_position(telemetry, *GOAL, within=2 * 300 / 128)
        time.sleep(3.0)  # past both timeouts, MAVSDK streaming its setpoints
        assert telemetry.armed()
        offboard.stop()
    report = vehicle.report()
    assert report["armed"] and report["refused"] == {}
    asked = report["commands"]
    assert asked["MAV_CMD_REQUEST_MESSAGE"] >= 1  # AUTOPILOT_VERSION on connecting
    assert asked["MAV_CMD_DO_SET_MODE"] >= 2  # offboard start and stop
    assert report["link"]["rx_by_type"]["SET_POSITION_TARGET_LOCAL_NED"] > 0


def test_mavsdk_flies_a_plain_vehicle_by_px4s_rules(spawn):
    with connected(spawn, 6, "--plain", "--max-speed=20", "--boot-time=0") as (system, vehicle):
        telemetry = Telemetry(system)
        wait_until(lambda: telemetry.flight_mode() == FlightMode.HOLD, "not in HOLD at boot")
        at_start_around_the_origin(telemetry)
        Action(system).arm()
        wait_until(telemetry.armed, "not armed")
        offboard = Offboard(system)
        # 10 m up: a PX4 flies a setpoint on the ground nowhere (measured of PX4 SITL)
        offboard.set_position_ned(PositionNedYaw(GOAL[0], GOAL[1], -10.0, 90.0))
        offboard.start()  # MAVSDK streams the setpoint before it asks for OFFBOARD
        wait_until(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, "not in OFFBOARD")
        wait_position(telemetry, *GOAL, within=1e-3)
        there = (-20.0, 30.0)
        latitude, longitude, _ = to_geodetic(DEFAULT_ORIGIN, *there)
        relative = PositionGlobalYaw.AltitudeType.REL_HOME
        offboard.set_position_global(
            PositionGlobalYaw(float(latitude), float(longitude), 10.0, 0.0, relative)
        )
        wait_position(telemetry, *there, within=0.02)
        offboard.stop()
        wait_until(lambda: telemetry.flight_mode() == FlightMode.HOLD, "not back in HOLD")
    report = vehicle.report()
    assert report["armed"] and report["refused"] == {} and report["mode"] == "HOLD"
    assert report["commands"]["MAV_CMD_DO_SET_MODE"] >= 2  # offboard start and stop
    received = report["link"]["rx_by_type"]
    assert received["SET_POSITION_TARGET_LOCAL_NED"] > 0
    assert received["SET_POSITION_TARGET_GLOBAL_INT"] > 0
