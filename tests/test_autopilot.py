"""The plain autopilot (vehicle_sim/autopilot.py): a vehicle that behaves on MAVLink as a stock
PX4 or ArduPilot copter does. In-process with explicit times: arming, modes, PX4's offboard rules
(a setpoint stream > 2 Hz to switch, COM_OF_LOSS_T to fall back to HOLD), flight at the speed
limit, refusals, geodetic setpoints, FORMATION_* ignored; then one `formation vehicle --plain`
process on real loopback sockets. These vehicles boot at once (boot_s=0) and fly at ALTITUDE:
the measured boot, take-off, landing and streams are tests/test_autopilot_flight.py's."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest
from harness import from_system, of_type, receive, vehicle_args

from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, Origin, to_geodetic
from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import position_target
from vehicle_sim.autopilot import MAX_SPEED, PlainConfig, PlainVehicle
from vehicle_sim.fence import Fence
from vehicle_sim.firmware import ARDUPILOT, PX4, PX4_BOOT_S, PX4_HOLD, PX4_OFFBOARD

START = (10.0, 20.0)
GOAL = (40.0, 60.0)  # 50 m away: 3-4-5
ACCEPTED = dialect.MAV_RESULT_ACCEPTED
DENIED = dialect.MAV_RESULT_DENIED
REJECTED = dialect.MAV_RESULT_TEMPORARILY_REJECTED
ARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = dialect.MAV_CMD_DO_SET_MODE
CUSTOM = dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = dialect.MAV_MODE_FLAG_SAFETY_ARMED
DT = 0.05
"""Its control period (CONTROL_RATE_HZ) and the GCS's setpoint period here (20 Hz, as MAVSDK)."""
ALTITUDE = 10.0
"""m above home: the setpoints' (PX4 takes off for a setpoint above the ground)."""


def make(boot_s: float | None = 0.0, **config) -> PlainVehicle:
    """A plain vehicle at START, started at 0 and booted at once (boot_s=None: as measured)."""
    return PlainVehicle(PlainConfig(sysid=3, start=START, boot_s=boot_s, **config), 0.0)


def send(vehicle: PlainVehicle, msg, now: float = 0.0) -> list:
    """What the vehicle answers msg from the GCS, as the GCS receives it."""
    replies = vehicle.receive(from_system(msg, GCS_SYSID, GCS_COMPID), now)
    return [from_system(reply, vehicle.sysid, VEHICLE_COMPID) for reply in replies]


def command(cmd: int, *params: float):
    """COMMAND_LONG to vehicle 3: its param1... (the rest 0)."""
    padded = (*params, *(0.0,) * (7 - len(params)))
    return dialect.MAVLink_command_long_message(3, VEHICLE_COMPID, cmd, 0, *padded)


def ask(vehicle: PlainVehicle, cmd: int, *params: float, now: float = 0.0):
    """The result of the command's COMMAND_ACK and the texts of the STATUSTEXTs after it."""
    ack, *rest = send(vehicle, command(cmd, *params), now)
    assert ack.get_type() == "COMMAND_ACK" and ack.command == cmd
    return ack.result, [m.text for m in rest if m.get_type() == "STATUSTEXT"]


def offboard(vehicle: PlainVehicle, now: float = 0.0):
    return ask(vehicle, SET_MODE, CUSTOM, 6, 0, now=now)


def setpoint(x: float, y: float, yaw: float | None = None, altitude: float = ALTITUDE):
    return position_target(3, x, y, -altitude, yaw=yaw)


def flying(now: float = 0.0, **config) -> PlainVehicle:
    """Armed, streaming, in OFFBOARD at `now` (its setpoint stream started 0.1 s before)."""
    vehicle = make(**config)
    assert ask(vehicle, ARM, 1.0, now=now - 0.1) == (ACCEPTED, [])
    send(vehicle, setpoint(*START), now - 0.1)
    assert offboard(vehicle, now) == (ACCEPTED, [])
    vehicle.step(now)
    return vehicle


def fly(vehicle: PlainVehicle, target, start: float, until: float, period: float = DT) -> list:
    """Stream `target` and step the vehicle every `period` from start to until; its positions."""
    positions = []
    for k in range(1, round((until - start) / period) + 1):
        now = start + k * period
        send(vehicle, setpoint(*target), now)
        vehicle.step(now)
        assert vehicle.watchdog(now) == []
        positions.append(vehicle.position.copy())
    return positions


# -- what it announces ---------------------------------------------------------------------------


def test_it_announces_itself_as_a_disarmed_px4_quadrotor_in_hold():
    beat, extended, gps, home, status = make().beat_messages(0.0)
    assert (beat.type, beat.autopilot) == (dialect.MAV_TYPE_QUADROTOR, dialect.MAV_AUTOPILOT_PX4)
    assert beat.base_mode == CUSTOM and beat.custom_mode == PX4_HOLD == (4 << 16) | (3 << 24)
    assert beat.system_status == dialect.MAV_STATE_STANDBY
    assert extended.landed_state == dialect.MAV_LANDED_STATE_ON_GROUND
    assert gps.fix_type == dialect.GPS_FIX_TYPE_3D_FIX and home.get_type() == "HOME_POSITION"
    assert status.get_type() == "SYS_STATUS"  # (measured: PX4 streams it unasked)


def test_as_ardupilot_it_announces_itself_as_an_ardupilot_copter_in_stabilize():
    beat = make(firmware=ARDUPILOT).heartbeat()
    assert (beat.autopilot, beat.custom_mode) == (dialect.MAV_AUTOPILOT_ARDUPILOTMEGA, 0)


def test_its_telemetry_is_local_geodetic_and_level_attitude():
    local, global_, attitude = make(origin=Origin(-33.9, 18.4, 12.0)).telemetry_messages(1.5)
    assert (local.x, local.y, local.z, local.time_boot_ms) == (*START, 0.0, 1500)
    latitude, longitude, altitude = to_geodetic(Origin(-33.9, 18.4, 12.0), *START)
    assert (global_.lat, global_.lon) == (round(latitude * 1e7), round(longitude * 1e7))
    assert (global_.alt, global_.relative_alt, global_.hdg) == (12_000, 0, 0)
    assert (attitude.roll, attitude.pitch, attitude.yaw) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    "msgid",
    [
        dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
        dialect.MAVLINK_MSG_ID_HOME_POSITION,
        dialect.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
        dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        dialect.MAVLINK_MSG_ID_ATTITUDE,
    ],
)
def test_it_answers_what_mavsdk_requests_on_connecting(msgid):
    ack, answer = send(make(), command(dialect.MAV_CMD_REQUEST_MESSAGE, msgid))
    assert ack.result == ACCEPTED and answer.get_msgId() == msgid


def test_the_telemetry_rate_is_set_through_any_of_its_telemetry_messages():
    vehicle = make()
    set_interval = dialect.MAV_CMD_SET_MESSAGE_INTERVAL
    assert ask(vehicle, set_interval, dialect.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000)[0] == 0
    assert vehicle.telemetry_period == pytest.approx(0.2)
    ack, interval = send(vehicle, command(dialect.MAV_CMD_GET_MESSAGE_INTERVAL, 30))  # ATTITUDE
    assert ack.result == ACCEPTED and interval.interval_us == 200_000


# -- arming and modes ----------------------------------------------------------------------------


def test_arming_is_acknowledged_shown_and_sets_home_where_it_is():
    vehicle = flying(1.0)
    fly(vehicle, GOAL, 1.0, 6.0)
    assert tuple(vehicle.position) == GOAL
    beat = vehicle.heartbeat()
    assert beat.base_mode & ARMED_FLAG and beat.system_status == dialect.MAV_STATE_ACTIVE
    assert vehicle.home(6.0).x == START[0]
    assert ask(vehicle, ARM, 0.0, now=6.0) == (ACCEPTED, [])
    assert ask(vehicle, ARM, 1.0, now=6.0) == (ACCEPTED, [])
    assert (vehicle.home(6.0).x, vehicle.home(6.0).y) == GOAL


def test_nonsense_arming_is_denied_with_statustext():
    vehicle = make()
    assert ask(vehicle, ARM, 0.5) == (DENIED, ["command refused: arm/disarm param1 0.5"])
    assert not vehicle.armed


@pytest.mark.parametrize(("main", "sub", "name"), [(3, 0, "POSCTL"), (4, 3, "HOLD")])
def test_px4_modes_are_set_by_main_and_sub_mode_and_shown_in_the_heartbeat(main, sub, name):
    vehicle = make()
    assert ask(vehicle, SET_MODE, CUSTOM, main, sub) == (ACCEPTED, [])
    assert vehicle.mode == name and vehicle.heartbeat().custom_mode == (main << 16) | (sub << 24)


@pytest.mark.parametrize(
    ("params", "result", "text"),
    [
        ((CUSTOM, 4, 4), REJECTED, "mode 4/4 not available"),  # AUTO.MISSION: not simulated
        ((CUSTOM, 9, 0), REJECTED, "mode 9/0 not available"),
        ((0, 6, 0), REJECTED, "base mode without a custom mode"),
        ((CUSTOM, math.nan, 0), DENIED, "mode nan/0"),
        ((CUSTOM, 6.5, 0), DENIED, "mode 6.5/0"),
        ((CUSTOM, 300, 0), DENIED, "mode 300/0"),
    ],
)
def test_modes_it_does_not_have_are_refused_with_statustext(params, result, text):
    vehicle = make()
    assert ask(vehicle, SET_MODE, *params) == (result, [f"command refused: {text}"])
    assert vehicle.mode == "HOLD" and vehicle.refused == {"command": 1}


# -- PX4's offboard rules ------------------------------------------------------------------------


def test_offboard_without_a_setpoint_stream_is_refused():
    vehicle = make()
    ask(vehicle, ARM, 1.0)
    refusal = (REJECTED, ["command refused: no setpoint stream for offboard"])
    assert offboard(vehicle, 1.0) == refusal
    send(vehicle, setpoint(*GOAL), 1.0)
    assert offboard(vehicle, 1.51) == refusal  # the last setpoint is older than 1 / 2 Hz
    assert offboard(vehicle, 1.49) == (ACCEPTED, [])
    assert vehicle.mode == "OFFBOARD" and vehicle.heartbeat().custom_mode == PX4_OFFBOARD == 6 << 16


def test_setpoints_outside_offboard_keep_the_stream_but_do_not_move_it():
    vehicle = make()
    ask(vehicle, ARM, 1.0)
    for k in range(20):
        assert send(vehicle, setpoint(*GOAL), k * DT) == []  # no echo: not the target in force
        vehicle.step(k * DT)
    assert tuple(vehicle.position) == START and vehicle.watchdog(1.0) == []


def test_in_offboard_it_flies_straight_to_the_setpoint_at_its_speed_limit_and_stops():
    vehicle = flying(1.0)
    positions = fly(vehicle, GOAL, 1.0, 6.0)
    direction = np.subtract(GOAL, START) / 50.0
    for k, position in enumerate(positions[:80], start=1):  # 50 m at 12 m/s: 4.17 s
        expected = np.add(START, direction * min(MAX_SPEED * k * DT, 50.0))
        np.testing.assert_allclose(position, expected, atol=1e-9)
    assert tuple(positions[83]) == GOAL and all(tuple(p) == GOAL for p in positions[84:])
    np.testing.assert_allclose(vehicle.velocity, 0.0)


def test_its_velocity_and_heading_are_reported_while_it_flies():
    vehicle = flying(1.0)
    fly(vehicle, GOAL, 1.0, 2.0)
    send(vehicle, setpoint(*GOAL, yaw=math.pi / 2), 2.0 + DT)
    vehicle.step(2.0 + DT)
    local, global_, attitude = vehicle.telemetry_messages(2.0 + DT)
    assert (local.vx, local.vy) == pytest.approx((0.6 * MAX_SPEED, 0.8 * MAX_SPEED))
    assert (global_.vx, global_.vy, global_.hdg) == (720, 960, 9000)
    assert attitude.yaw == pytest.approx(math.pi / 2)
    gps = vehicle.gps_raw(2.0 + DT)
    assert gps.vel == 1200 and gps.cog == round(math.degrees(math.atan2(0.8, 0.6)) * 100)


def test_the_path_does_not_depend_on_how_often_it_steps():
    fast, slow = flying(1.0), flying(1.0)
    fly(fast, GOAL, 1.0, 3.0, period=DT)
    fly(slow, GOAL, 1.0, 3.0, period=0.4)
    np.testing.assert_allclose(fast.position, slow.position, atol=1e-9)


def test_a_setpoint_echo_confirms_the_target_in_force():
    vehicle = flying(1.0)
    [echo] = send(vehicle, setpoint(*GOAL, yaw=0.5), 1.05)
    assert echo.get_type() == "POSITION_TARGET_LOCAL_NED" and (echo.x, echo.y) == GOAL
    assert echo.type_mask == 2552 and echo.yaw == pytest.approx(0.5)


def test_without_setpoints_for_com_of_loss_t_it_holds_says_so_and_stays_out_of_offboard():
    vehicle = flying(1.0)
    fly(vehicle, GOAL, 1.0, 2.0)
    stopped = vehicle.position.copy()
    vehicle.step(2.5)  # still in offboard: it flies on toward the last setpoint
    assert vehicle.watchdog(3.0) == []
    [text] = vehicle.watchdog(3.01)
    assert from_system(text, 3).text == "failsafe: no offboard setpoint for 1.0 s, holding"
    assert vehicle.mode == "HOLD" and vehicle.watchdog(3.5) == []
    assert vehicle.heartbeat().system_status == dialect.MAV_STATE_CRITICAL
    held = vehicle.position.copy()
    assert np.linalg.norm(held - stopped) == pytest.approx(0.5 * MAX_SPEED)
    send(vehicle, setpoint(*GOAL), 3.6)
    vehicle.step(3.7)
    assert tuple(vehicle.position) == tuple(held) and vehicle.mode == "HOLD"
    assert offboard(vehicle, 3.7) == (ACCEPTED, [])
    assert vehicle.heartbeat().system_status == dialect.MAV_STATE_ACTIVE


def test_the_setpoint_timeout_is_its_option():
    vehicle = flying(1.0, setpoint_timeout_s=0.25)
    assert vehicle.watchdog(1.15) == [] and len(vehicle.watchdog(1.16)) == 1  # streamed at 0.9


def test_a_new_mode_flies_only_setpoints_that_come_in_it():
    vehicle = flying(1.0)
    fly(vehicle, GOAL, 1.0, 1.5)
    assert ask(vehicle, SET_MODE, CUSTOM, 4, 3, now=1.5) == (ACCEPTED, [])
    send(vehicle, setpoint(*GOAL), 1.9)  # in HOLD: it keeps the stream up, nothing more
    vehicle.step(2.0)
    held = tuple(vehicle.position)
    assert offboard(vehicle, 2.0) == (ACCEPTED, [])
    vehicle.step(2.2)  # no setpoint came in OFFBOARD yet: it holds
    assert tuple(vehicle.position) == held
    fly(vehicle, GOAL, 2.2, 3.0)
    assert tuple(vehicle.position) != held


def test_disarmed_it_does_not_move():
    vehicle = flying(1.0)
    ask(vehicle, ARM, 0.0, now=1.0)
    fly(vehicle, GOAL, 1.0, 2.0)
    assert tuple(vehicle.position) == START


# -- refusals ------------------------------------------------------------------------------------


def altered(msg, **fields):
    """msg with these fields set to other values."""
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def local_setpoint(**fields):
    return altered(setpoint(*GOAL), **fields)


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (local_setpoint(x=math.nan), "not a finite position"),
        (local_setpoint(yaw=math.inf), "not a finite position"),
        (setpoint(900.0, 0.0), "(900.0, 0.0) outside the fence"),
        (local_setpoint(coordinate_frame=dialect.MAV_FRAME_BODY_NED), "frame 8"),
        (local_setpoint(type_mask=0b110111000111), "type_mask 3527"),  # velocity
    ],
)
def test_setpoints_it_cannot_fly_are_refused_with_statustext(msg, reason):
    vehicle = flying(1.0)
    [text] = send(vehicle, msg, 1.05)
    assert text.get_type() == "STATUSTEXT" and text.text.startswith(f"setpoint refused: {reason}")
    assert vehicle.refused == {"setpoint": 1}
    vehicle.step(1.5)
    assert tuple(vehicle.position) == START


def global_setpoint(north: float, east: float, **fields):
    latitude, longitude, _ = to_geodetic(DEFAULT_ORIGIN, north, east)
    msg = dialect.MAVLink_set_position_target_global_int_message(
        0, 3, VEHICLE_COMPID, dialect.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3576,
        round(float(latitude) * 1e7), round(float(longitude) * 1e7), 10.0, *(0.0,) * 8,
    )  # fmt: skip
    return altered(msg, **fields)


def test_a_geodetic_setpoint_is_flown_to_its_place_in_the_local_frame():
    vehicle = flying(1.0)
    [echo] = send(vehicle, global_setpoint(*GOAL), 1.0)
    assert echo.get_type() == "POSITION_TARGET_GLOBAL_INT"
    for k in range(1, 120):
        send(vehicle, global_setpoint(*GOAL), 1.0 + k * DT)
        vehicle.step(1.0 + k * DT)
    np.testing.assert_allclose(vehicle.position, GOAL, atol=0.02)  # 1e-7 degrees: 1.1 cm


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"coordinate_frame": dialect.MAV_FRAME_LOCAL_NED}, "frame 1"),
        ({"type_mask": 0}, "type_mask 0"),
        ({"alt": math.nan}, "not a finite position"),
        ({"lat_int": 910_000_000}, "latitude 910000000"),
    ],
)
def test_geodetic_setpoints_it_cannot_fly_are_refused_with_statustext(fields, reason):
    vehicle = flying(1.0)
    [text] = send(vehicle, global_setpoint(*GOAL, **fields), 1.05)
    assert text.text.startswith(f"setpoint refused: {reason}")


def test_a_geodetic_setpoint_outside_the_fence_is_refused():
    vehicle = flying(1.0, fence=Fence.rectangle((-50.0, -50.0), (50.0, 50.0)))
    [text] = send(vehicle, global_setpoint(60.0, 0.0), 1.05)
    assert text.text == "setpoint refused: (60.0, 0.0) outside the fence"


# -- no knowledge of our dialect -----------------------------------------------------------------


@pytest.mark.parametrize(
    "msg",
    [
        dialect.MAVLink_formation_follow_message(3, VEHICLE_COMPID, 1, 0, *GOAL),
        dialect.MAVLink_formation_tick_message(0, 1),
        dialect.MAVLink_formation_state_message(0, 1, 12.0, 20.0, 12.0, 21.0, 0),
    ],
)
def test_formation_messages_are_ignored_as_an_autopilot_ignores_unknown_ids(msg):
    vehicle = flying(1.0)
    assert send(vehicle, msg, 1.05) == []
    vehicle.step(1.5)
    assert tuple(vehicle.position) == START and vehicle.refused == {}
    assert (vehicle.setpoint.target == START).all() and vehicle.mode == "OFFBOARD"


# -- ArduPilot -----------------------------------------------------------------------------------


def test_ardupilot_guided_takes_setpoints_without_a_stream_and_holds_the_last_one():
    vehicle = make(firmware=ARDUPILOT)
    ask(vehicle, ARM, 1.0)
    send(vehicle, setpoint(*GOAL), 0.0)  # outside GUIDED: ignored
    assert ask(vehicle, SET_MODE, CUSTOM, 4, now=1.0) == (ACCEPTED, [])
    assert vehicle.mode == "GUIDED" and vehicle.heartbeat().custom_mode == 4
    assert ask(vehicle, dialect.MAV_CMD_NAV_TAKEOFF, *(0.0,) * 6, ALTITUDE, now=1.0)[0] == ACCEPTED
    vehicle.step(2.0)
    assert tuple(vehicle.position) == START
    [echo] = send(vehicle, setpoint(*GOAL), 2.0)
    assert echo.get_type() == "POSITION_TARGET_LOCAL_NED"
    for k in range(1, 200):  # no stream: one setpoint, held for 10 s
        vehicle.step(2.0 + k * DT)
        assert vehicle.watchdog(2.0 + k * DT) == []
    assert tuple(vehicle.position) == GOAL and vehicle.mode == "GUIDED"


def test_ardupilot_refuses_a_mode_it_does_not_have_as_failed():
    vehicle = make(firmware=ARDUPILOT)
    assert ask(vehicle, SET_MODE, CUSTOM, 6) == (
        dialect.MAV_RESULT_FAILED,
        ["command refused: mode 6/0 not available"],
    )


# -- configuration and report --------------------------------------------------------------------


@pytest.mark.parametrize(
    ("config", "problem"),
    [
        ({"max_speed": 0.0}, "--max-speed must be a finite m/s > 0, got 0.0"),
        ({"max_speed": math.nan}, "--max-speed must be a finite m/s > 0, got nan"),
        ({"setpoint_timeout_s": -1.0}, "--setpoint-timeout must be a finite number of seconds"),
        ({"sysid": 251}, "vehicle system id must be in 1..250, got 251"),
        ({"start": (900.0, 0.0)}, "start (900.0, 0.0) is outside the fence"),
    ],
)
def test_a_configuration_it_cannot_fly_is_refused(config, problem):
    with pytest.raises(InputError, match=problem.replace("(", r"\(").replace(")", r"\)")):
        PlainConfig(**({"sysid": 3, "start": START} | config))


def test_its_report_is_its_exact_state_with_autopilot_and_mode():
    vehicle = flying(1.0)
    fly(vehicle, GOAL, 1.0, 2.0)
    report = json.loads(json.dumps(vehicle.report()))
    assert report == {
        "sysid": 3,
        "position": [float(v) for v in vehicle.position],
        "armed": True,
        "refused": {},
        "commands": {"MAV_CMD_COMPONENT_ARM_DISARM": 1, "MAV_CMD_DO_SET_MODE": 1},
        "autopilot": "px4",
        "mode": "OFFBOARD",
        "altitude": vehicle.altitude,
    }
    assert PX4.name == "px4"


# -- one process ---------------------------------------------------------------------------------


@pytest.mark.process
def test_a_plain_vehicle_process_arms_switches_to_offboard_flies_and_holds(spawn, hub: Link):
    origin = "--origin=-33.9,18.4,12"
    start = f"--start={START[0]},{START[1]}"
    child = spawn(*vehicle_args(3, hub.port, "--plain", origin, start, "--boot-time=0"))
    got = receive(hub, lambda g: of_type(g, "GLOBAL_POSITION_INT") and of_type(g, "HEARTBEAT"))
    beat = of_type(got, "HEARTBEAT")[0]
    assert (beat.autopilot, beat.custom_mode) == (dialect.MAV_AUTOPILOT_PX4, PX4_HOLD)
    position = of_type(got, "GLOBAL_POSITION_INT")[0]
    latitude, longitude, _ = to_geodetic(Origin(-33.9, 18.4), *START)
    assert (position.lat, position.lon, position.alt) == (
        round(float(latitude) * 1e7),
        round(float(longitude) * 1e7),
        12_000,
    )

    def acked(cmd: int, *params: float) -> int:
        hub.send(command(cmd, *params), to=3)
        return of_type(receive(hub, lambda g: of_type(g, "COMMAND_ACK")), "COMMAND_ACK")[0].result

    # Arming retried every second while refused, as the station does: --boot-time=0 arms at
    # once where `formation vehicle` passes it on, the measured 35 s of PX4 where it does not.
    deadline = time.monotonic() + PX4_BOOT_S + 10.0
    while (armed := acked(ARM, 1.0)) == REJECTED and time.monotonic() < deadline:
        time.sleep(1.0)
    assert armed == ACCEPTED
    assert acked(SET_MODE, CUSTOM, 6, 0) == REJECTED  # no setpoint stream yet
    hub.send(dialect.MAVLink_formation_follow_message(3, VEHICLE_COMPID, 1, 0, 0.0, 0.0), to=3)
    hub.send(setpoint(*GOAL), to=3)  # the stream starts
    assert acked(SET_MODE, CUSTOM, 6, 0) == ACCEPTED

    def there(got) -> bool:
        hub.send(setpoint(*GOAL), to=3)
        local = of_type(got[-10:], "LOCAL_POSITION_NED")
        return bool(local) and (local[-1].x, local[-1].y) == pytest.approx(GOAL, abs=1e-3)

    receive(hub, there)
    held = receive(hub, lambda g: any("holding" in m.text for m in of_type(g, "STATUSTEXT")))
    assert [m.text for m in of_type(held, "STATUSTEXT")] == [
        "failsafe: no offboard setpoint for 1.0 s, holding"
    ]
    report = child.report()
    assert report["position"] == list(GOAL) and report["mode"] == "HOLD"
    refused = {k: v for k, v in report["refused"].items() if k != "arming"}
    assert refused == {"command": 1} and report["link"]["rx_by_type"]["FORMATION_FOLLOW"]
