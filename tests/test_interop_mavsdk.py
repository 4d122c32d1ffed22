"""MAVSDK-Python 4.x (the in-process MAVSDK library, a GCS we did not write) with our vehicle:
it discovers the vehicle, reads its position, arms it and moves it with offboard position
setpoints (which it streams at 20 Hz with type_mask 2552)."""

from __future__ import annotations

import math
import time

import pytest
from harness import TIMEOUT_S, free_port, vehicle_args

mavsdk = pytest.importorskip("mavsdk", minversion="4", reason="MAVSDK-Python 4.x not installed")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import Offboard, PositionNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import Telemetry  # noqa: E402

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


def test_mavsdk_discovers_reads_arms_and_moves_the_vehicle(spawn):
    port = free_port()
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    sdk = mavsdk.Mavsdk(config)
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        vehicle = spawn(*vehicle_args(4, port, f"--start={START[0]},{START[1]}", "--slot-rate=20"))
        system = sdk.first_autopilot(TIMEOUT_S)
        assert system is not None and system.get_system_id() == 4
        telemetry = Telemetry(system)
        wait_position(telemetry, *START, within=1e-3)
        Action(system).arm()
        offboard = Offboard(system)
        offboard.set_position_ned(PositionNedYaw(GOAL[0], GOAL[1], 0.0, 90.0))
        offboard.start()
        wait_position(telemetry, *GOAL, within=2 * 300 / 128)
        offboard.stop()
    finally:
        sdk.destroy()
    report = vehicle.report()
    assert report["armed"] and report["refused"] == {}
    asked = report["commands"]
    assert asked["MAV_CMD_REQUEST_MESSAGE"] >= 1  # AUTOPILOT_VERSION on connecting
    assert asked["MAV_CMD_DO_SET_MODE"] >= 2  # offboard start and stop
    assert report["link"]["rx_by_type"]["SET_POSITION_TARGET_LOCAL_NED"] > 0
