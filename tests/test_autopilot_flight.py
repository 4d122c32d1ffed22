"""The plain autopilot (vehicle_sim/autopilot.py) as the real ones were measured
(/work/shared/sitl/README.md, ArduCopter and PX4 SITL with pymavlink): boot time and arming
refusals, altitude, take-off, disarming on the ground, landing, what it streams, ArduPilot's
setpoint frames; then the ground station's way of flying one, end to end. In-process, time
passed in: nothing sleeps."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest
from harness import from_system

from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, Origin, to_geodetic
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import position_target
from protocol.timers import Timer
from vehicle_sim import command as vehicle_command
from vehicle_sim.autopilot import PlainConfig, PlainVehicle
from vehicle_sim.firmware import (
    ARDUPILOT,
    ARDUPILOT_BOOT_S,
    ARDUPILOT_CLIMB_RATE,
    GROUND_DISARM_S,
    LAND_SPEED,
    PX4,
    PX4_BOOT_S,
    PX4_CLIMB_RATE,
    PX4_LAND,
)

START = (10.0, 20.0)
GOAL = (40.0, 60.0)
ALTITUDE = 10.0
ACCEPTED = dialect.MAV_RESULT_ACCEPTED
FAILED = dialect.MAV_RESULT_FAILED
REJECTED = dialect.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = dialect.MAV_RESULT_UNSUPPORTED
ARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = dialect.MAV_CMD_DO_SET_MODE
TAKEOFF = dialect.MAV_CMD_NAV_TAKEOFF
LAND = dialect.MAV_CMD_NAV_LAND
SET_INTERVAL = dialect.MAV_CMD_SET_MESSAGE_INTERVAL
CUSTOM = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = dialect.MAV_MODE_FLAG_SAFETY_ARMED
GUIDED, OFFBOARD = 4, 6
ON_GROUND = dialect.MAV_LANDED_STATE_ON_GROUND
IN_AIR = dialect.MAV_LANDED_STATE_IN_AIR
TAKING_OFF = dialect.MAV_LANDED_STATE_TAKEOFF
LANDING = dialect.MAV_LANDED_STATE_LANDING
DT = 0.05
GLOBAL_POSITION_INT = dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
LOCAL_POSITION_NED = dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED
SYS_STATUS = dialect.MAVLINK_MSG_ID_SYS_STATUS
EXTENDED_SYS_STATE = dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
HOME_POSITION = dialect.MAVLINK_MSG_ID_HOME_POSITION
STATION_STREAMS = (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, SYS_STATUS, EXTENDED_SYS_STATE,
                   HOME_POSITION)  # fmt: skip
"""What the ground station asks a plain vehicle to stream (SET_MESSAGE_INTERVAL)."""


def make(firmware=PX4, boot_s: float | None = None, **config) -> PlainVehicle:
    """A plain vehicle started at 0, booting as measured unless boot_s is given."""
    plain = PlainConfig(sysid=3, start=START, firmware=firmware, boot_s=boot_s, **config)
    return PlainVehicle(plain, 0.0)


def send(vehicle: PlainVehicle, msg, now: float) -> list:
    """What the vehicle answers msg from the GCS, as the GCS receives it."""
    replies = vehicle.receive(from_system(msg, GCS_SYSID, GCS_COMPID), now)
    return [from_system(reply, vehicle.sysid, VEHICLE_COMPID) for reply in replies]


def command(cmd: int, *params: float):
    padded = (*params, *(0.0,) * (7 - len(params)))
    return dialect.MAVLink_command_long_message(3, VEHICLE_COMPID, cmd, 0, *padded)


def ask(vehicle: PlainVehicle, cmd: int, *params: float, now: float):
    """The COMMAND_ACK's result and the (severity, text) of the STATUSTEXTs after it."""
    ack, *rest = send(vehicle, command(cmd, *params), now)
    assert ack.get_type() == "COMMAND_ACK" and ack.command == cmd
    return ack.result, [(m.severity, m.text) for m in rest if m.get_type() == "STATUSTEXT"]


def result(vehicle: PlainVehicle, cmd: int, *params: float, now: float) -> int:
    return ask(vehicle, cmd, *params, now=now)[0]


def local(x: float, y: float, altitude: float = ALTITUDE, frame=dialect.MAV_FRAME_LOCAL_NED):
    msg = position_target(3, x, y, -altitude)
    msg.coordinate_frame = frame
    return msg


def global_setpoint(north: float, east: float, alt: float = ALTITUDE, frame: int = 6, origin=None):
    """SET_POSITION_TARGET_GLOBAL_INT as the station sends it: frame 6, type mask 3576."""
    latitude, longitude, _ = to_geodetic(origin or DEFAULT_ORIGIN, north, east)
    return dialect.MAVLink_set_position_target_global_int_message(
        0, 3, VEHICLE_COMPID, frame, 3576,
        round(float(latitude) * 1e7), round(float(longitude) * 1e7), alt, *(0.0,) * 8,
    )  # fmt: skip


def texts(replies) -> list[str]:
    return [m.text for m in replies if m.get_type() == "STATUSTEXT"]


def steps(vehicle: PlainVehicle, start: float, until: float, every=None) -> list:
    """Step it every DT from start to until (sending every(now) first, if given); all it told."""
    told = []
    for k in range(1, round((until - start) / DT) + 1):
        now = start + k * DT
        if every is not None:
            send(vehicle, every(now), now)
        told += vehicle.step(now) + vehicle.watchdog(now)
    return [from_system(m, 3) for m in told]


def ardupilot_in_guided(boot_s: float = 0.0, now: float = 0.0) -> PlainVehicle:
    """An ArduPilot armed in GUIDED on the ground at `now`."""
    vehicle = make(ARDUPILOT, boot_s=boot_s)
    assert result(vehicle, SET_MODE, CUSTOM, GUIDED, now=now) == ACCEPTED
    assert result(vehicle, ARM, 1.0, now=now) == ACCEPTED
    return vehicle


def ardupilot_flying(now: float = 0.0) -> PlainVehicle:
    """An ArduPilot taken off to ALTITUDE at START (its take-off command at 0)."""
    vehicle = ardupilot_in_guided()
    assert result(vehicle, TAKEOFF, *(0.0,) * 6, ALTITUDE, now=0.0) == ACCEPTED
    steps(vehicle, 0.0, now)
    return vehicle


def px4_flying(now: float = 0.0) -> PlainVehicle:
    """A PX4 in OFFBOARD taken off to ALTITUDE at START (its setpoints from 0)."""
    vehicle = make(PX4, boot_s=0.0)
    send(vehicle, local(*START), 0.0)
    assert result(vehicle, SET_MODE, CUSTOM, OFFBOARD, now=0.0) == ACCEPTED
    assert result(vehicle, ARM, 1.0, now=0.0) == ACCEPTED
    steps(vehicle, 0.0, now, every=lambda t: local(*START))
    return vehicle


# -- boot time and arming ------------------------------------------------------------------------


def test_ardupilot_refuses_arming_for_its_boot_time_as_measured_41_5_s():
    vehicle = make(ARDUPILOT)
    for now in (0.0, 10.0, 30.0, 41.49):
        assert result(vehicle, ARM, 1.0, now=now) == FAILED and not vehicle.armed
    assert result(vehicle, ARM, 1.0, now=ARDUPILOT_BOOT_S) == ACCEPTED and vehicle.armed
    assert vehicle.refused == {"arming": 4}


@pytest.mark.parametrize(
    ("now", "expected"),
    [
        (1.0, ["Arm: System not initialised"]),
        (10.0, ["Arm: AHRS: waiting for home", "Arm: Accels inconsistent",
                "Arm: Gyros inconsistent"]),
        (30.0, ["Arm: Need Position Estimate"]),
    ],
)  # fmt: skip
def test_ardupilot_arming_refusals_tell_the_measured_phases_as_critical_statustexts(now, expected):
    """(measured: "System not initialised" to 3 s, "AHRS: waiting for home" to 20 s, "Need
    Position Estimate" to 41.5 s, severity 2)."""
    refusal = ask(make(ARDUPILOT), ARM, 1.0, now=now)
    assert refusal == (FAILED, [(dialect.MAV_SEVERITY_CRITICAL, text) for text in expected])


def test_ardupilot_arming_phases_scale_to_its_boot_time():
    vehicle = make(ARDUPILOT, boot_s=4.15)  # a tenth of the measured 41.5 s
    assert ask(vehicle, ARM, 1.0, now=0.29)[1][0][1] == "Arm: System not initialised"
    assert ask(vehicle, ARM, 1.0, now=0.31)[1][0][1] == "Arm: AHRS: waiting for home"
    assert ask(vehicle, ARM, 1.0, now=2.01)[1] == [(2, "Arm: Need Position Estimate")]
    assert ask(vehicle, ARM, 1.0, now=4.15)[0] == ACCEPTED


def test_ardupilot_says_arming_motors_when_armed_as_measured():
    vehicle = make(ARDUPILOT, boot_s=0.0)
    assert ask(vehicle, ARM, 1.0, now=0.0) == (ACCEPTED, [(dialect.MAV_SEVERITY_INFO,
                                                           "Arming motors")])  # fmt: skip


def test_px4_refuses_arming_temporarily_for_its_boot_time_as_measured_35_s_without_statustext():
    vehicle = make(PX4)
    for now in (0.0, 20.0, 34.99):
        assert ask(vehicle, ARM, 1.0, now=now) == (REJECTED, [])
    assert ask(vehicle, ARM, 1.0, now=PX4_BOOT_S) == (ACCEPTED, [])


def test_ardupilot_accepts_guided_right_after_boot_as_measured():
    vehicle = make(ARDUPILOT)
    assert result(vehicle, SET_MODE, CUSTOM, GUIDED, now=0.0) == ACCEPTED
    assert vehicle.heartbeat().custom_mode == GUIDED


def test_px4_accepts_offboard_at_boot_when_setpoints_already_stream_as_measured():
    vehicle = make(PX4)
    send(vehicle, local(*START), 0.0)
    assert result(vehicle, SET_MODE, CUSTOM, OFFBOARD, now=0.3) == ACCEPTED
    assert vehicle.heartbeat().custom_mode == 393216  # 6 << 16


def test_the_boot_time_defaults_to_the_firmwares_measured_one():
    assert make(ARDUPILOT).config.boot_time_s == ARDUPILOT_BOOT_S == 41.5
    assert make(PX4).config.boot_time_s == PX4_BOOT_S == 35.0
    assert make(PX4, boot_s=3.0).config.boot_time_s == 3.0


@pytest.mark.parametrize("boot_s", [-1.0, math.nan, math.inf])
def test_a_boot_time_that_is_not_a_finite_number_of_seconds_is_refused_naming_the_option(boot_s):
    with pytest.raises(InputError, match="--boot-time must be a finite number of seconds >= 0"):
        PlainConfig(sysid=3, start=START, boot_s=boot_s)


def test_boot_time_is_an_option_of_the_plain_autopilot_group():
    parser = vehicle_command.add_parser(argparse.ArgumentParser().add_subparsers())
    args = parser.parse_args(["--sysid=3", "--plain", "--boot-time", "2.5"])
    assert args.boot_time == 2.5
    assert parser.parse_args(["--sysid=3", "--plain"]).boot_time is None
    group = next(g for g in parser._action_groups if g.title == "plain autopilot")
    assert "--boot-time" in {s for a in group._group_actions for s in a.option_strings}


def test_ardupilot_global_position_reads_0_0_until_its_ekf_origin_as_measured_20_s_of_41_5():
    vehicle = make(ARDUPILOT)
    early, late = vehicle.global_position(19.9), vehicle.global_position(20.0)
    assert (early.lat, early.lon) == (0, 0) and (late.lat, late.lon) != (0, 0)
    scaled = make(ARDUPILOT, boot_s=8.3)  # origin at 8.3 * 20 / 41.5 = 4 s
    assert scaled.global_position(3.99).lat == 0 and scaled.global_position(4.0).lat != 0


def test_px4_sends_no_global_position_until_its_estimate_as_measured_35_s():
    vehicle = make(PX4)
    ids = [m.get_msgId() for m in vehicle.telemetry_messages(34.9)]
    assert GLOBAL_POSITION_INT not in ids and LOCAL_POSITION_NED in ids
    assert GLOBAL_POSITION_INT in [m.get_msgId() for m in vehicle.telemetry_messages(35.0)]


# -- altitude and take-off -----------------------------------------------------------------------


def test_ardupilot_takes_off_by_nav_takeoff_in_guided_as_measured_9_5_m_in_8_3_s():
    vehicle = ardupilot_in_guided()
    assert result(vehicle, TAKEOFF, *(0.0,) * 6, ALTITUDE, now=0.0) == ACCEPTED
    assert vehicle.landed_state() == TAKING_OFF
    steps(vehicle, 0.0, 8.3)
    assert vehicle.altitude == pytest.approx(9.5, abs=0.01)  # ARDUPILOT_CLIMB_RATE: 9.5 / 8.3
    assert tuple(vehicle.position) == START  # it climbs where it is
    steps(vehicle, 8.3, 9.0)
    assert vehicle.altitude == ALTITUDE and vehicle.landed_state() == IN_AIR
    assert abs(ARDUPILOT_CLIMB_RATE - 1.15) < 0.01  # the measured average


@pytest.mark.parametrize(
    ("mode", "arm"), [(GUIDED, False), (0, True)], ids=["disarmed", "in STABILIZE"]
)
def test_ardupilot_refuses_nav_takeoff_unless_armed_in_guided_with_failed(mode, arm):
    vehicle = make(ARDUPILOT, boot_s=0.0)
    send(vehicle, command(SET_MODE, CUSTOM, mode), 0.0)
    if arm:
        send(vehicle, command(ARM, 1.0), 0.0)
    assert result(vehicle, TAKEOFF, *(0.0,) * 6, ALTITUDE, now=0.0) == FAILED
    steps(vehicle, 0.0, 1.0)
    assert vehicle.altitude == 0.0 and vehicle.landed_state() == ON_GROUND


def test_ardupilot_ignores_position_targets_on_the_ground_silently_as_measured():
    vehicle = ardupilot_in_guided()
    assert send(vehicle, local(*GOAL), 0.5) == []
    assert send(vehicle, global_setpoint(*GOAL), 0.5) == []
    steps(vehicle, 0.5, 2.0)
    assert tuple(vehicle.position) == START and vehicle.altitude == 0.0
    assert vehicle.setpoint is None and vehicle.refused == {}


def test_ardupilot_holds_its_takeoff_altitude_until_a_setpoint_gives_another_at_the_climb_rate():
    vehicle = ardupilot_flying(10.0)
    assert vehicle.altitude == ALTITUDE
    [echo] = send(vehicle, global_setpoint(*GOAL, alt=20.0), 10.0)
    assert echo.get_type() == "POSITION_TARGET_GLOBAL_INT"
    steps(vehicle, 10.0, 12.0)
    assert vehicle.altitude == pytest.approx(ALTITUDE + 2.0 * ARDUPILOT_CLIMB_RATE)
    assert vehicle.landed_state() == IN_AIR
    steps(vehicle, 12.0, 25.0)
    assert vehicle.altitude == 20.0
    np.testing.assert_allclose(vehicle.position, GOAL, atol=0.02)


def test_px4_takes_off_by_itself_for_an_offboard_setpoint_above_ground_as_measured_2_7_m_s():
    """(measured: a setpoint at z = -10 in OFFBOARD took it to 9.8 m in about 5 s, climbing at
    2.7 m/s; its spool-up is not simulated)."""
    vehicle = make(PX4, boot_s=0.0)
    send(vehicle, local(*START), 0.0)
    result(vehicle, SET_MODE, CUSTOM, OFFBOARD, now=0.0)
    result(vehicle, ARM, 1.0, now=0.0)
    steps(vehicle, 0.0, 0.05, every=lambda t: local(*START))
    assert vehicle.landed_state() == TAKING_OFF
    steps(vehicle, 0.05, 3.6, every=lambda t: local(*START))
    assert vehicle.altitude == pytest.approx(3.6 * PX4_CLIMB_RATE)
    steps(vehicle, 3.6, 5.0, every=lambda t: local(*START))
    assert vehicle.altitude == ALTITUDE and vehicle.landed_state() == IN_AIR


def test_px4_stays_on_the_ground_for_an_offboard_setpoint_at_ground_level():
    vehicle = make(PX4, boot_s=0.0)
    send(vehicle, local(*GOAL, altitude=0.0), 0.0)
    result(vehicle, SET_MODE, CUSTOM, OFFBOARD, now=0.0)
    result(vehicle, ARM, 1.0, now=0.0)
    steps(vehicle, 0.0, 2.0, every=lambda t: local(*GOAL, altitude=0.0))
    assert vehicle.landed_state() == ON_GROUND and tuple(vehicle.position) == START


@pytest.mark.parametrize(
    ("frame", "alt"),
    [(dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, ALTITUDE),
     (dialect.MAV_FRAME_GLOBAL_INT, 12.0 + ALTITUDE)],
    ids=["relative to home", "above sea level"],
)  # fmt: skip
def test_px4_takes_off_for_a_global_setpoint_of_10_m_above_home(frame, alt):
    """(measured: alt 10 in GLOBAL_RELATIVE_ALT_INT takes it off as z = -10 does; GLOBAL_INT's
    alt is above sea level: the origin's 12 m are subtracted)."""
    origin = Origin(-33.9, 18.4, 12.0)
    vehicle = make(PX4, boot_s=0.0, origin=origin)
    every = lambda t: global_setpoint(*GOAL, alt=alt, frame=frame, origin=origin)  # noqa: E731
    send(vehicle, every(0.0), 0.0)
    result(vehicle, SET_MODE, CUSTOM, OFFBOARD, now=0.0)
    result(vehicle, ARM, 1.0, now=0.0)
    steps(vehicle, 0.0, 6.0, every=every)
    assert vehicle.altitude == pytest.approx(ALTITUDE)
    np.testing.assert_allclose(vehicle.position, GOAL, atol=0.02)


def test_its_altitude_is_in_local_z_global_alt_and_relative_alt_and_landed_state():
    """(measured: GLOBAL_POSITION_INT.relative_alt is millimetres above home, LOCAL_POSITION_NED.z
    is -altitude)."""
    vehicle = make(ARDUPILOT, boot_s=0.0, origin=Origin(-33.9, 18.4, 12.0))
    result(vehicle, SET_MODE, CUSTOM, GUIDED, now=0.0)
    result(vehicle, ARM, 1.0, now=0.0)
    result(vehicle, TAKEOFF, *(0.0,) * 6, ALTITUDE, now=0.0)
    steps(vehicle, 0.0, 4.0)
    climbed = 4.0 * ARDUPILOT_CLIMB_RATE
    position, local_ned = vehicle.global_position(4.0), vehicle.telemetry(4.0)
    assert position.relative_alt == round(climbed * 1000)
    assert position.alt == round((12.0 + climbed) * 1000)
    assert position.vz == round(-ARDUPILOT_CLIMB_RATE * 100)  # cm/s, positive down
    assert local_ned.z == pytest.approx(-climbed) and local_ned.vz == pytest.approx(
        -ARDUPILOT_CLIMB_RATE
    )
    assert vehicle.extended_state().landed_state == TAKING_OFF
    assert vehicle.gps_raw(4.0).alt == position.alt


# -- disarming on the ground ---------------------------------------------------------------------


def test_ardupilot_disarms_itself_10_s_after_arming_without_take_off_as_measured_disarm_delay():
    vehicle = ardupilot_in_guided(now=1.0)
    assert steps(vehicle, 1.0, 10.95) == [] and vehicle.armed
    told = steps(vehicle, 10.95, 11.0)
    assert texts(told) == ["Disarming motors"] and not vehicle.armed
    assert not vehicle.heartbeat().base_mode & ARMED_FLAG


def test_px4_disarms_itself_10_s_after_arming_without_take_off_as_measured_com_disarm_prflt():
    vehicle = make(PX4, boot_s=0.0)
    result(vehicle, ARM, 1.0, now=0.0)
    steps(vehicle, 0.0, 9.95)
    assert vehicle.armed
    assert steps(vehicle, 9.95, 10.0) == [] and not vehicle.armed  # PX4 tells nothing
    assert GROUND_DISARM_S == 10.0


def test_once_taken_off_it_does_not_disarm_after_10_s():
    vehicle = ardupilot_flying(30.0)
    assert vehicle.armed and vehicle.altitude == ALTITUDE


# -- landing -------------------------------------------------------------------------------------


@pytest.mark.parametrize("firmware", [ARDUPILOT, PX4], ids=["ardupilot", "px4"])
def test_nav_land_descends_at_0_5_m_s_and_disarms_at_touch_down_as_measured_10_m_in_20_s(firmware):
    vehicle = ardupilot_flying(10.0) if firmware is ARDUPILOT else px4_flying(10.0)
    assert vehicle.altitude == ALTITUDE
    assert result(vehicle, LAND, now=10.0) == ACCEPTED
    assert vehicle.mode == "LAND" and vehicle.landed_state() == LANDING
    assert vehicle.heartbeat().custom_mode == (9 if firmware is ARDUPILOT else PX4_LAND)
    assert steps(vehicle, 10.0, 29.95) == [] and vehicle.armed
    assert vehicle.altitude == pytest.approx(ALTITUDE - 19.95 * LAND_SPEED)
    assert vehicle.telemetry(29.95).vz == pytest.approx(LAND_SPEED)
    told = steps(vehicle, 29.95, 30.0)
    assert not vehicle.armed and vehicle.altitude == 0.0 and vehicle.landed_state() == ON_GROUND
    assert texts(told) == (["Disarming motors"] if firmware is ARDUPILOT else [])
    assert tuple(vehicle.position) == START  # it lands where it is


def test_ardupilot_do_set_mode_land_lands_as_nav_land_as_measured():
    vehicle = ardupilot_flying(10.0)
    assert result(vehicle, SET_MODE, CUSTOM, 9, now=10.0) == ACCEPTED
    assert vehicle.heartbeat().custom_mode == 9 and vehicle.landed_state() == LANDING
    assert texts(steps(vehicle, 10.0, 30.0)) == ["Disarming motors"] and not vehicle.armed


def test_a_mode_change_while_landing_ends_the_landing_and_holds():
    vehicle = ardupilot_flying(10.0)
    result(vehicle, LAND, now=10.0)
    steps(vehicle, 10.0, 12.0)
    assert result(vehicle, SET_MODE, CUSTOM, GUIDED, now=12.0) == ACCEPTED
    assert vehicle.landed_state() == IN_AIR
    steps(vehicle, 12.0, 14.0)
    assert vehicle.altitude == pytest.approx(ALTITUDE - 2.0 * LAND_SPEED) and vehicle.armed


def test_px4_land_is_auto_land_main_mode_4_sub_mode_6():
    vehicle = make(PX4, boot_s=0.0)
    assert result(vehicle, SET_MODE, CUSTOM, 4, 6, now=0.0) == ACCEPTED
    assert vehicle.mode == "LAND" and vehicle.heartbeat().custom_mode == (4 << 16) | (6 << 24)


def test_in_land_setpoints_do_not_move_it():
    vehicle = px4_flying(10.0)
    result(vehicle, LAND, now=10.0)
    steps(vehicle, 10.0, 12.0, every=lambda t: local(*GOAL, altitude=30.0))
    assert tuple(vehicle.position) == START
    assert vehicle.altitude == pytest.approx(ALTITUDE - 2.0 * LAND_SPEED)


# -- what it streams -----------------------------------------------------------------------------


def test_ardupilot_streams_nothing_but_heartbeat_until_asked_as_measured():
    vehicle = make(ARDUPILOT)
    assert [m.get_type() for m in vehicle.beat_messages(1.0)] == ["HEARTBEAT"]
    assert vehicle.telemetry_period is None and vehicle.telemetry_messages(1.0) == []


def test_ardupilot_set_message_interval_starts_each_asked_stream_at_its_rate_as_measured():
    vehicle = make(ARDUPILOT)
    for msgid in STATION_STREAMS:
        assert result(vehicle, SET_INTERVAL, msgid, 200_000, now=0.0) == ACCEPTED
    assert result(vehicle, SET_INTERVAL, SYS_STATUS, 1_000_000, now=0.0) == ACCEPTED
    assert vehicle.telemetry_period == pytest.approx(0.2)
    timer, sent = Timer(0.0), []
    for k in range(51):  # 10 s of the telemetry timer, as the process's loop keeps it
        now = k * 0.2 + 1e-9  # on the timer's ticks, whatever their rounding
        if timer.due(now, vehicle.telemetry_period):
            sent += [m.get_type() for m in vehicle.telemetry_messages(now)]
    assert sent.count("GLOBAL_POSITION_INT") == sent.count("HOME_POSITION") == 51
    assert sent.count("LOCAL_POSITION_NED") == sent.count("EXTENDED_SYS_STATE") == 51
    assert sent.count("SYS_STATUS") == 11
    assert [m.get_type() for m in vehicle.beat_messages(10.0)] == ["HEARTBEAT"]


def test_ardupilot_message_interval_minus_1_stops_a_stream_and_0_is_the_default_rate():
    vehicle = make(ARDUPILOT, telemetry_rate=4.0)
    result(vehicle, SET_INTERVAL, GLOBAL_POSITION_INT, 0, now=0.0)
    assert vehicle.streams == {GLOBAL_POSITION_INT: 0.25}
    ack, interval = send(vehicle, command(dialect.MAV_CMD_GET_MESSAGE_INTERVAL, 33), 0.0)
    assert interval.interval_us == 250_000
    result(vehicle, SET_INTERVAL, GLOBAL_POSITION_INT, -1, now=1.0)
    assert vehicle.streams == {} and vehicle.telemetry_period is None
    ack, interval = send(vehicle, command(dialect.MAV_CMD_GET_MESSAGE_INTERVAL, 33), 1.0)
    assert interval.interval_us == -1
    assert result(vehicle, SET_INTERVAL, 12345, 100_000, now=1.0) == UNSUPPORTED


def test_ardupilot_request_data_stream_starts_its_position_stream():
    vehicle = make(ARDUPILOT)
    position = dialect.MAV_DATA_STREAM_POSITION
    send(vehicle, dialect.MAVLink_request_data_stream_message(3, 1, position, 4, 1), 0.0)
    assert vehicle.streams == {LOCAL_POSITION_NED: 0.25, GLOBAL_POSITION_INT: 0.25}
    send(vehicle, dialect.MAVLink_request_data_stream_message(3, 1, position, 0, 0), 1.0)
    assert vehicle.streams == {}


def test_px4_request_data_stream_sets_its_position_telemetry_rate_as_before():
    vehicle = make(PX4, boot_s=0.0)
    position = dialect.MAV_DATA_STREAM_POSITION
    send(vehicle, dialect.MAVLink_request_data_stream_message(3, 1, position, 4, 1), 0.0)
    group = (LOCAL_POSITION_NED, GLOBAL_POSITION_INT, dialect.MAVLINK_MSG_ID_ATTITUDE)
    assert vehicle.streams == dict.fromkeys(group, 0.25) and vehicle.telemetry_period == 0.25
    status = dialect.MAV_DATA_STREAM_EXTENDED_STATUS
    send(vehicle, dialect.MAVLink_request_data_stream_message(3, 1, status, 4, 0), 0.0)
    assert vehicle.telemetry_period == 0.25  # PX4's beat is not ArduPilot's stream groups


def test_px4_streams_its_telemetry_sys_status_and_extended_sys_state_unasked_as_measured():
    vehicle = make(PX4, boot_s=0.0)
    beat = {m.get_type() for m in vehicle.beat_messages(0.0)}
    assert {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE"} <= beat
    telemetry = {m.get_type() for m in vehicle.telemetry_messages(0.0)}
    assert {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"} <= telemetry


def test_px4_takes_the_stations_message_intervals():
    vehicle = make(PX4, boot_s=0.0)
    for msgid in STATION_STREAMS:
        assert result(vehicle, SET_INTERVAL, msgid, 200_000, now=0.0) == ACCEPTED
    assert [m.get_type() for m in vehicle.beat_messages(0.0)] == ["HEARTBEAT", "GPS_RAW_INT"]
    sent = {m.get_type() for m in vehicle.telemetry_messages(0.0)}
    assert {"SYS_STATUS", "EXTENDED_SYS_STATE", "HOME_POSITION", "ATTITUDE"} <= sent


def test_sys_status_shows_gps_and_ahrs_healthy_once_booted():
    vehicle = make(ARDUPILOT)
    gps_ahrs = dialect.MAV_SYS_STATUS_SENSOR_GPS | dialect.MAV_SYS_STATUS_AHRS
    assert not vehicle.sys_status(1.0).onboard_control_sensors_health & gps_ahrs
    assert vehicle.sys_status(41.5).onboard_control_sensors_health & gps_ahrs == gps_ahrs


# -- ArduPilot's setpoint frames -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("frame", "heading", "x", "y", "expected"),
    [
        (dialect.MAV_FRAME_LOCAL_NED, 0.0, 40.0, 60.0, (40.0, 60.0)),
        (dialect.MAV_FRAME_LOCAL_OFFSET_NED, 0.0, 30.0, 40.0, (40.0, 60.0)),
        (dialect.MAV_FRAME_BODY_NED, math.pi / 2, 40.0, -30.0, (40.0, 60.0)),  # heading east
        (dialect.MAV_FRAME_BODY_OFFSET_NED, math.pi / 2, 40.0, -30.0, (40.0, 60.0)),
    ],
)
def test_ardupilot_flies_local_targets_in_its_measured_frames(frame, heading, x, y, expected):
    """(measured: LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED; offset and body
    frames from where it is, body frames turned by its heading, z added to its altitude)."""
    vehicle = ardupilot_flying(10.0)
    vehicle.heading = heading
    msg = local(x, y, altitude=5.0 if frame != dialect.MAV_FRAME_LOCAL_NED else 15.0, frame=frame)
    [echo] = send(vehicle, msg, 10.0)
    assert echo.get_type() == "POSITION_TARGET_LOCAL_NED"
    steps(vehicle, 10.0, 30.0)
    np.testing.assert_allclose(vehicle.position, expected, atol=1e-9)
    assert vehicle.altitude == pytest.approx(15.0)


def test_ardupilot_drops_a_target_in_another_frame_and_stops_and_holds_as_measured():
    vehicle = ardupilot_flying(10.0)
    send(vehicle, local(*GOAL), 10.0)
    steps(vehicle, 10.0, 11.0)
    here = vehicle.position.copy()
    assert send(vehicle, local(0.0, 0.0, frame=dialect.MAV_FRAME_GLOBAL), 11.0) == []
    steps(vehicle, 11.0, 13.0)
    assert tuple(vehicle.position) == tuple(here) and vehicle.altitude == ALTITUDE
    assert vehicle.refused == {"setpoint": 1}


def test_ardupilot_drops_targets_outside_guided_silently_as_measured():
    vehicle = ardupilot_flying(10.0)
    result(vehicle, SET_MODE, CUSTOM, 5, now=10.0)  # LOITER
    assert send(vehicle, local(*GOAL), 10.0) == []
    assert send(vehicle, global_setpoint(*GOAL), 10.0) == []
    steps(vehicle, 10.0, 12.0)
    assert tuple(vehicle.position) == START and vehicle.refused == {}


def test_ardupilot_takes_global_targets_above_sea_level_in_global_int():
    vehicle = make(ARDUPILOT, boot_s=0.0, origin=Origin(-33.9, 18.4, 12.0))
    result(vehicle, SET_MODE, CUSTOM, GUIDED, now=0.0)
    result(vehicle, ARM, 1.0, now=0.0)
    result(vehicle, TAKEOFF, *(0.0,) * 6, ALTITUDE, now=0.0)
    origin = Origin(-33.9, 18.4, 12.0)
    send(vehicle, global_setpoint(*GOAL, alt=32.0, frame=5, origin=origin), 0.1)
    steps(vehicle, 0.1, 30.0)
    assert vehicle.altitude == pytest.approx(20.0)
    np.testing.assert_allclose(vehicle.position, GOAL, atol=0.02)


# -- the ground station's way, end to end --------------------------------------------------------


class Station:
    """The ground station's side of the contract, in-process: it asks for STATION_STREAMS, streams
    SET_POSITION_TARGET_GLOBAL_INT (frame 6, type mask 3576, alt ALTITUDE) at 5 Hz from the start,
    sets the mode (ArduPilot GUIDED, PX4 OFFBOARD), arms (retried every second while refused),
    takes ArduPilot off with NAV_TAKEOFF, waits for relative_alt within 1 m of the altitude, then
    sends NAV_LAND and waits for a HEARTBEAT disarmed. The vehicle runs as `serve` runs it: beat
    every second, telemetry at its period, a step every DT."""

    def __init__(self, vehicle: PlainVehicle) -> None:
        self.vehicle = vehicle
        self.heard: list = []
        self.events: dict[str, float] = {}
        self.arm_results: list[int] = []
        self.landed_from = math.nan
        """Its altitude when the station sent NAV_LAND."""

    def tell(self, msg, now: float) -> list:
        replies = send(self.vehicle, msg, now)
        self.heard += [(now, m) for m in replies]
        return replies

    def fly(self, until: float = 200.0) -> dict[str, float]:
        vehicle, ardupilot = self.vehicle, self.vehicle.firmware is ARDUPILOT
        beat, telemetry, setpoints, arming = Timer(1.0), Timer(0.0), Timer(0.0), Timer(0.0)
        for msgid in STATION_STREAMS:
            assert self.tell(command(SET_INTERVAL, msgid, 200_000), 0.0)[0].result == ACCEPTED
        relative_alt, mode_set = None, False
        for k in range(round(until / DT) + 1):
            now = k * DT
            if setpoints.due(now, 0.2):
                self.tell(global_setpoint(*GOAL), now)
            if not mode_set:
                mode = GUIDED if ardupilot else OFFBOARD
                assert self.tell(command(SET_MODE, CUSTOM, mode), now)[0].result == ACCEPTED
                mode_set = True
            if "armed" not in self.events and arming.due(now, 1.0):
                ack = self.tell(command(ARM, 1.0), now)[0]
                self.arm_results.append(ack.result)
                if ack.result == ACCEPTED:
                    self.events["armed"] = now
                    if ardupilot:
                        ack = self.tell(command(TAKEOFF, *(0.0,) * 6, ALTITUDE), now)[0]
                        assert ack.result == ACCEPTED
            out = vehicle.beat_messages(now) if beat.due(now, 1.0) else []
            if telemetry.due(now, vehicle.telemetry_period):
                out += vehicle.telemetry_messages(now)
            out += vehicle.step(now) + vehicle.watchdog(now)
            for msg in (from_system(m, 3) for m in out):
                self.heard.append((now, msg))
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    relative_alt = msg.relative_alt / 1000
                disarmed = msg.get_type() == "HEARTBEAT" and not msg.base_mode & ARMED_FLAG
                if disarmed and "land" in self.events:
                    self.events["disarmed"] = now
                    return self.events
            there = relative_alt is not None and abs(relative_alt - ALTITUDE) <= 1.0
            if "armed" in self.events and "at altitude" not in self.events and there:
                self.events["at altitude"] = now
                assert self.tell(command(LAND), now)[0].result == ACCEPTED
                self.events["land"], self.landed_from = now, vehicle.altitude
        raise AssertionError(f"not landed by {until} s: {self.events}")

    def types(self, start: float, end: float) -> set[str]:
        return {m.get_type() for t, m in self.heard if start <= t < end}


def test_the_station_flies_an_ardupilot_as_measured_boot_guided_takeoff_land_disarmed():
    vehicle = make(ARDUPILOT)
    station = Station(vehicle)
    events = station.fly()
    assert events["armed"] == pytest.approx(42.0)  # the first retry after 41.5 s
    assert set(station.arm_results[:-1]) == {FAILED} and station.arm_results[-1] == ACCEPTED
    climb = events["at altitude"] - events["armed"]  # to 9 m at 1.15 m/s
    assert climb == pytest.approx(9.0 / ARDUPILOT_CLIMB_RATE, abs=0.3)
    landing = station.landed_from / LAND_SPEED  # seen within a second (its HEARTBEAT)
    assert landing <= events["disarmed"] - events["land"] <= landing + 1.0
    np.testing.assert_allclose(vehicle.position, GOAL, atol=1.0)  # it flew there on the way up
    assert not vehicle.armed and vehicle.altitude == 0.0 and vehicle.mode == "LAND"
    heard = [m.text for t, m in station.heard if m.get_type() == "STATUSTEXT"]
    assert heard[0] == "Arm: System not initialised" and "Arming motors" in heard
    assert heard[-1] == "Disarming motors"
    assert {"GLOBAL_POSITION_INT", "SYS_STATUS", "HOME_POSITION"} <= station.types(1.0, 2.0)


def test_the_station_flies_a_px4_as_measured_boot_offboard_takeoff_land_disarmed():
    vehicle = make(PX4)
    station = Station(vehicle)
    events = station.fly()
    assert events["armed"] == pytest.approx(35.0)
    assert set(station.arm_results[:-1]) == {REJECTED} and station.arm_results[-1] == ACCEPTED
    climb = events["at altitude"] - events["armed"]
    assert climb == pytest.approx(9.0 / PX4_CLIMB_RATE, abs=0.3)
    landing = station.landed_from / LAND_SPEED
    assert landing <= events["disarmed"] - events["land"] <= landing + 1.0
    assert not vehicle.armed and vehicle.altitude == 0.0 and vehicle.mode == "LAND"
    assert "GLOBAL_POSITION_INT" not in station.types(0.0, 35.0)
    assert "GLOBAL_POSITION_INT" in station.types(35.0, 36.0)
