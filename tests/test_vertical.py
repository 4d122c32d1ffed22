"""Our vehicles' altitude: the vertical take-off and landing as pure functions, and a vehicle that
takes off on NAV_TAKEOFF, reports its altitude, flies the plane only once up there, and lands."""

from __future__ import annotations

import math

import pytest
from harness import from_system

from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import command_long, position_target
from vehicle_sim.battery import BatteryParams
from vehicle_sim.failsafe import FailsafeTimes
from vehicle_sim.fence import Fence
from vehicle_sim.vehicle import Vehicle, VehicleConfig
from vehicle_sim.vertical import (
    IN_AIR,
    LANDING,
    ON_GROUND,
    TAKING_OFF,
    Vertical,
    flown,
    landing,
    taken_off,
)

START = (10.0, 20.0)
ARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = dialect.MAV_CMD_NAV_TAKEOFF
LAND = dialect.MAV_CMD_NAV_LAND
ACCEPTED = dialect.MAV_RESULT_ACCEPTED


def test_a_take_off_climbs_at_the_climb_rate_and_ends_in_the_air_at_its_altitude():
    climbing = taken_off(Vertical(), 10.0)
    assert climbing.flight == TAKING_OFF and climbing.moving_vertically
    after_1s = flown(climbing, 1.0, 3.0, 1.0)
    assert (after_1s.flight, after_1s.altitude, after_1s.speed) == (TAKING_OFF, 3.0, 3.0)
    up = flown(after_1s, 3.0, 3.0, 1.0)
    assert (up.flight, up.altitude) == (IN_AIR, 10.0) and not up.moving_vertically
    assert flown(up, 5.0, 3.0, 1.0) == Vertical(IN_AIR, 10.0, 10.0, 0.0)


def test_a_landing_descends_at_the_descent_rate_to_the_ground():
    down = landing(Vertical(IN_AIR, 10.0, 10.0))
    halfway = flown(down, 5.0, 3.0, 1.0)
    assert (halfway.flight, halfway.altitude, halfway.speed) == (LANDING, 5.0, -1.0)
    assert flown(halfway, 6.0, 3.0, 1.0).flight == ON_GROUND


def test_a_new_altitude_in_the_air_is_flown_without_leaving_the_air():
    higher = taken_off(Vertical(IN_AIR, 10.0, 10.0), 14.0)
    assert higher.flight == IN_AIR and not higher.moving_vertically
    assert flown(higher, 1.0, 3.0, 1.0).altitude == 13.0


# -- a vehicle ------------------------------------------------------------------------------------


PATIENT = FailsafeTimes(gcs_timeout_s=100.0, land_after_s=100.0, setpoint_timeout_s=100.0)
"""No failsafe in these tests' few seconds without a ground station's heartbeat."""


def make(**config) -> Vehicle:
    return Vehicle(VehicleConfig(sysid=1, start=START, failsafe=PATIENT, **config), 0.0)


def send(vehicle: Vehicle, msg, now: float) -> list:
    replies = vehicle.receive(from_system(msg, GCS_SYSID, GCS_COMPID), now)
    return [from_system(reply, 1, VEHICLE_COMPID) for reply in replies]


def command(vehicle: Vehicle, cmd: int, now: float, *params: float):
    ack, *rest = send(vehicle, command_long(1, cmd, *params), now)
    assert ack.get_type() == "COMMAND_ACK" and ack.command == cmd
    return ack.result, rest


def take_off(vehicle: Vehicle, altitude: float, now: float = 0.0):
    assert command(vehicle, ARM, now, 1.0) == (ACCEPTED, [])
    return command(vehicle, TAKEOFF, now, 0, 0, 0, 0, 0, 0, altitude)


def landed_states(replies: list) -> list[int]:
    return [m.landed_state for m in replies if m.get_type() == "EXTENDED_SYS_STATE"]


def moves(vehicle: Vehicle, now: float) -> bool:
    state = vehicle.decide(now)
    return (state.next_x, state.next_y) != (state.x, state.y)


def test_it_takes_off_vertically_reports_its_altitude_and_flies_the_plane_once_up():
    vehicle = make()
    result, replies = take_off(vehicle, 6.0)
    assert result == ACCEPTED and landed_states(replies) == [TAKING_OFF]
    send(vehicle, position_target(1, 60.0, 20.0), 0.0)
    assert vehicle.watchdog(1.0) == [] and vehicle.altitude == 3.0
    assert not moves(vehicle, 1.0)  # no move on the plane while it climbs
    telemetry = vehicle.telemetry(1.0)
    assert (telemetry.z, telemetry.vz) == (-3.0, -3.0)
    assert landed_states(vehicle.watchdog(2.0)) == [IN_AIR]
    assert vehicle.global_position(2.0).relative_alt == 6000
    assert moves(vehicle, 2.1) and vehicle.altitude == 6.0


def test_nav_land_in_the_air_descends_then_touches_down_disarmed():
    vehicle = make()
    take_off(vehicle, 4.0)
    vehicle.watchdog(2.0)
    result, replies = command(vehicle, LAND, 2.0)
    assert result == ACCEPTED and [m.text for m in replies[:1]] == ["landing"]
    assert landed_states(replies) == [LANDING]
    send(vehicle, position_target(1, 60.0, 20.0), 2.0)
    assert vehicle.watchdog(4.0) == [] and vehicle.altitude == 2.0 and not moves(vehicle, 4.0)
    down = vehicle.watchdog(6.0)
    assert [m.get_type() for m in down] == ["STATUSTEXT", "HEARTBEAT", "EXTENDED_SYS_STATE"]
    assert down[0].text == "landed" and landed_states(down) == [ON_GROUND]
    assert not vehicle.armed and vehicle.altitude == 0.0


@pytest.mark.parametrize(
    ("armed", "altitude", "result", "text"),
    [
        (False, 5.0, dialect.MAV_RESULT_FAILED, "command refused: take-off: not armed"),
        (True, math.nan, dialect.MAV_RESULT_DENIED, "command refused: take-off altitude nan"),
        (True, 0.0, dialect.MAV_RESULT_DENIED, "command refused: take-off altitude 0"),
        (
            True,
            50.0,
            dialect.MAV_RESULT_DENIED,
            "command refused: take-off 50 m: over ceiling 30 m",
        ),
    ],
)
def test_a_take_off_it_cannot_make_is_refused_with_the_reason(armed, altitude, result, text):
    fence = Fence(((-100.0, -100.0), (100.0, -100.0), (100.0, 100.0), (-100.0, 100.0)), 30.0)
    vehicle = make(fence=fence)
    if armed:
        command(vehicle, ARM, 0.0, 1.0)
    got, replies = command(vehicle, TAKEOFF, 0.0, 0, 0, 0, 0, 0, 0, altitude)
    assert got == result and [m.text for m in replies] == [text]
    assert vehicle.vertical == Vertical()


def test_a_low_battery_in_the_air_lands_it_by_descending_and_says_so_once():
    vehicle = make(battery=BatteryParams(endurance_s=10.0, spread=0.0, start=0.12))
    take_off(vehicle, 3.0)
    vehicle.watchdog(1.0)
    vehicle.drain(1.0, 0.0)  # under 10%
    said = vehicle.watchdog(1.1)
    left = vehicle.battery.percent
    assert [m.text for m in said if m.get_type() == "STATUSTEXT"] == [f"battery {left}%: landing"]
    assert vehicle.armed and vehicle.vertical.flight == LANDING
    assert vehicle.watchdog(1.2) == []  # said once
    down = vehicle.watchdog(5.0)
    assert [m.text for m in down if m.get_type() == "STATUSTEXT"] == ["landed"]
    assert not vehicle.armed


def test_a_kill_in_the_air_stops_its_motors_it_is_on_the_ground_at_once():
    vehicle = make()
    take_off(vehicle, 5.0)
    vehicle.watchdog(3.0)
    assert command(vehicle, ARM, 3.0, 0.0, 21196.0)[0] == ACCEPTED
    assert vehicle.altitude == 0.0 and vehicle.vertical.flight == ON_GROUND


def test_a_take_off_while_it_lands_calls_the_landing_off_and_climbs_again():
    vehicle = make()
    take_off(vehicle, 4.0)
    vehicle.watchdog(2.0)
    command(vehicle, LAND, 2.0)
    vehicle.watchdog(3.0)  # down to 3 m
    result, replies = command(vehicle, TAKEOFF, 3.0, 0, 0, 0, 0, 0, 0, 6.0)
    assert result == ACCEPTED and landed_states(replies) == [TAKING_OFF]
    assert landed_states(vehicle.watchdog(4.0)) == [IN_AIR] and vehicle.altitude == 6.0
    assert vehicle.armed
