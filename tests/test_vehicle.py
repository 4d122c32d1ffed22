"""The simulated vehicle's logic in-process: what it announces, which commands, setpoints and
orders it accepts or refuses, following a relayed reference, lockstep ticks, its failsafe, and
(on a fake link) the clocks `serve` keeps. No sockets, no processes: explicit times instead of
clocks. Messages go through `wire` both ways, so they carry a source system id and float32 fields
as on a link."""

from __future__ import annotations

import json
import math
import signal
from itertools import pairwise

import pytest
from harness import TIMEOUT_S, from_system

from gcs.cli import main
from protocol.errors import InputError
from protocol.link import EVERYONE, Received
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, StateFlag, dialect
from protocol.messages import heartbeat, position_target
from protocol.signing import Parser
from vehicle_sim.failsafe import FailsafeTimes
from vehicle_sim.fence import Fence
from vehicle_sim.params import RuleParams
from vehicle_sim.process import open_link, serve, until_stopped
from vehicle_sim.vehicle import Vehicle, VehicleConfig

START = (10.0, 20.0)
RULE = RuleParams()
RING = RULE.ring_width
ACCEPTED = dialect.MAV_RESULT_ACCEPTED
DENIED = dialect.MAV_RESULT_DENIED
UNSUPPORTED = dialect.MAV_RESULT_UNSUPPORTED
ARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = dialect.MAV_CMD_DO_SET_MODE
REQUEST = dialect.MAV_CMD_REQUEST_MESSAGE
SET_INTERVAL = dialect.MAV_CMD_SET_MESSAGE_INTERVAL
GET_INTERVAL = dialect.MAV_CMD_GET_MESSAGE_INTERVAL
POSITION_ID = dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED
ARMED_FLAG = dialect.MAV_MODE_FLAG_SAFETY_ARMED
SMALL_ARENA = Fence.rectangle((-50.0, -50.0), (50.0, 50.0))


def wire(msg, sysid: int = GCS_SYSID, compid: int = GCS_COMPID):
    """msg as it arrives from (sysid, compid), by default from the GCS."""
    return from_system(msg, sysid, compid)


def make(sysid: int = 1, now: float = 0.0, **config) -> Vehicle:
    return Vehicle(VehicleConfig(sysid=sysid, start=START, **config), now)


def send(vehicle: Vehicle, msg, now: float = 0.0, source: int = GCS_SYSID) -> list:
    """What the vehicle answers msg from system `source`, as the sender receives it."""
    replies = vehicle.receive(wire(msg, source), now)
    return [wire(reply, vehicle.sysid, VEHICLE_COMPID) for reply in replies]


def command(target: int, cmd: int, p1: float = 0.0, p2: float = 0.0):
    return dialect.MAVLink_command_long_message(
        target, VEHICLE_COMPID, cmd, 0, p1, p2, 0, 0, 0, 0, 0
    )


def ask(vehicle: Vehicle, cmd: int, p1: float = 0.0, p2: float = 0.0, now: float = 0.0):
    """Send a COMMAND_LONG from the GCS; the result of its ACK and the replies after the ACK."""
    ack, *rest = send(vehicle, command(vehicle.sysid, cmd, p1, p2), now)
    assert ack.get_type() == "COMMAND_ACK" and ack.command == cmd
    assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)
    return ack.result, rest


def arm(vehicle: Vehicle) -> Vehicle:
    assert ask(vehicle, ARM, 1.0) == (ACCEPTED, [])
    return vehicle


def types(replies: list) -> list[str]:
    return [m.get_type() for m in replies]


def texts(replies: list) -> list[str]:
    return [m.text for m in replies if m.get_type() == "STATUSTEXT"]


def state_of(x: float, y: float, flags: int = 0):
    """A FORMATION_STATE of a vehicle that is at (x, y) and stays there (send it with the
    vehicle's id as source)."""
    return dialect.MAVLink_formation_state_message(0, 0, x, y, x, y, flags)


def follow(target: int, reference: int, x: float, y: float, phase: int = 1):
    return dialect.MAVLink_formation_follow_message(target, VEHICLE_COMPID, phase, reference, x, y)


def tick(slot: int, phase: int = 0):
    return dialect.MAVLink_formation_tick_message(slot, phase)


def fly(vehicle: Vehicle, slots: int, now: float = 0.0) -> list:
    """Decide `slots` slots in real time from `now` on; the states announcing them."""
    return [vehicle.decide(now + k * vehicle.slot_period) for k in range(slots)]


def distance(position, goal) -> float:
    return math.hypot(position[0] - goal[0], position[1] - goal[1])


# -- what it announces ---------------------------------------------------------------------------


def test_it_announces_itself_as_a_disarmed_quadrotor():
    beat = wire(make(7).heartbeat(), 7, VEHICLE_COMPID)
    assert beat.type == dialect.MAV_TYPE_QUADROTOR
    assert beat.autopilot == dialect.MAV_AUTOPILOT_GENERIC
    assert beat.base_mode == dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert beat.system_status == dialect.MAV_STATE_STANDBY
    assert beat.custom_mode == 0 and beat.mavlink_version == 3


def test_it_starts_with_a_pending_state_at_its_start_and_no_goal():
    vehicle = make()
    state = vehicle.last_state
    assert state.flags == StateFlag.PENDING
    assert (state.slot, state.phase) == (0, 0)
    assert (state.x, state.y) == (state.next_x, state.next_y) == START
    assert vehicle.goal is None and vehicle.slot == 0 and not vehicle.armed


def test_telemetry_is_the_position_at_rest_with_time_since_boot():
    position = make(now=100.0).telemetry(101.25)
    assert (position.x, position.y, position.z) == (*START, 0.0)
    assert (position.vx, position.vy, position.vz) == (0.0, 0.0, 0.0)
    assert position.time_boot_ms == 1250


def test_its_report_is_its_exact_state_as_json():
    vehicle = make(3)
    assert json.loads(json.dumps(vehicle.report())) == {
        "sysid": 3,
        "slot": 0,
        "altitude": 0.0,
        "position": list(START),
        "armed": False,
        "refused": {},
        "commands": {},
    }
    arm(vehicle)
    send(vehicle, position_target(3, 40.0, 60.0))
    fly(vehicle, 3)
    report = json.loads(json.dumps(vehicle.report()))
    assert report["position"] == vehicle.position.tolist() != list(START)  # float64, not float32
    assert (report["slot"], report["armed"]) == (3, True)
    assert report["commands"] == {"MAV_CMD_COMPONENT_ARM_DISARM": 1}


@pytest.mark.parametrize(
    "config",
    [
        {"sysid": 0},
        {"sysid": 251},
        {"slot_rate": 0.0},
        {"telemetry_rate": math.nan},
        {"start": (800.0, 0.0)},
        {"start": (0.0, 60.0), "fence": SMALL_ARENA},
    ],
)
def test_a_configuration_it_cannot_fly_is_refused(config):
    with pytest.raises(InputError):
        VehicleConfig(**({"sysid": 1, "start": START} | config))


@pytest.mark.parametrize(
    ("low", "high"),
    [((5.0, 5.0), (0.0, 0.0)), ((0.0, 5.0), (5.0, 5.0)), ((-math.inf, 0.0), (1.0, 1.0))],
)
def test_an_empty_or_endless_arena_is_refused(low, high):
    with pytest.raises(InputError):
        Fence.rectangle(low, high)


# -- what MAVSDK and MAVProxy ask on connecting --------------------------------------------------


@pytest.mark.parametrize(
    "request_",
    [
        (REQUEST, dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
        (dialect.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0),
    ],
)
def test_autopilot_version_tells_mavlink2_local_setpoints_its_version_and_uid(request_):
    result, [version] = ask(make(4), *request_)
    assert result == ACCEPTED and version.get_type() == "AUTOPILOT_VERSION"
    assert version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    assert version.flight_sw_version == (0 << 24) | (1 << 16) | dialect.FIRMWARE_VERSION_TYPE_DEV
    assert version.uid == 4


@pytest.mark.parametrize(
    "request_",
    [(dialect.MAV_CMD_GET_HOME_POSITION,), (REQUEST, dialect.MAVLINK_MSG_ID_HOME_POSITION)],
)
def test_home_is_the_start_in_the_local_frame(request_):
    # and geodetic around the origin: tests/test_geodetic.py
    result, [home] = ask(make(), *request_)
    assert result == ACCEPTED and home.get_type() == "HOME_POSITION"
    assert (home.x, home.y, home.z) == (*START, 0.0)


def test_requested_formation_state_is_the_latest_state():
    vehicle = make()
    result, [state] = ask(vehicle, REQUEST, dialect.MAVLINK_MSG_ID_FORMATION_STATE)
    assert result == ACCEPTED and state.flags == StateFlag.PENDING and state.slot == 0
    decided = vehicle.decide(0.0)
    _, [state] = ask(vehicle, REQUEST, dialect.MAVLINK_MSG_ID_FORMATION_STATE)
    assert state.to_dict() == wire(decided, 1, VEHICLE_COMPID).to_dict()


def test_heartbeat_and_telemetry_can_be_requested():
    vehicle = arm(make())
    _, [beat] = ask(vehicle, REQUEST, dialect.MAVLINK_MSG_ID_HEARTBEAT)
    assert beat.get_type() == "HEARTBEAT" and beat.base_mode & ARMED_FLAG
    _, [position] = ask(vehicle, REQUEST, POSITION_ID, now=2.0)
    assert (position.x, position.y, position.time_boot_ms) == (*START, 2000)


@pytest.mark.parametrize("msgid", [74, -1, 1e9])
def test_requesting_other_messages_is_unsupported(msgid):
    vehicle = make()
    assert ask(vehicle, REQUEST, msgid) == (UNSUPPORTED, [])
    assert vehicle.refused == {}


def test_requesting_a_message_id_that_is_not_a_number_is_denied_with_statustext():
    vehicle = make()
    result, replies = ask(vehicle, REQUEST, math.nan)
    assert result == DENIED
    assert texts(replies) == ["command refused: message id not finite"]
    assert vehicle.refused == {"command": 1}


def test_other_commands_are_unsupported_and_counted_by_name():
    vehicle = make()
    assert ask(vehicle, dialect.MAV_CMD_NAV_LOITER_UNLIM) == (UNSUPPORTED, [])
    assert ask(vehicle, 1) == (UNSUPPORTED, [])  # in no MAV_CMD enum
    arm(vehicle)
    assert vehicle.report()["commands"] == {
        "MAV_CMD_NAV_LOITER_UNLIM": 1,
        "1": 1,
        "MAV_CMD_COMPONENT_ARM_DISARM": 1,
    }


# -- message intervals and stream rates ----------------------------------------------------------


def interval_of(vehicle: Vehicle, msgid: int = POSITION_ID) -> int:
    result, [interval] = ask(vehicle, GET_INTERVAL, msgid)
    assert result == ACCEPTED and interval.message_id == msgid
    return interval.interval_us


def test_set_message_interval_sets_the_telemetry_period_and_get_reports_it():
    vehicle = make(telemetry_rate=2.0)
    assert interval_of(vehicle) == 500_000
    assert ask(vehicle, SET_INTERVAL, POSITION_ID, 20_000) == (ACCEPTED, [])
    assert vehicle.telemetry_period == pytest.approx(0.02)
    assert interval_of(vehicle) == 20_000
    assert ask(vehicle, SET_INTERVAL, POSITION_ID, 10_000) == (ACCEPTED, [])  # 100 Hz: the limit
    assert interval_of(vehicle) == 10_000


def test_message_interval_minus_one_stops_telemetry_and_zero_restores_the_default():
    vehicle = make(telemetry_rate=2.0)
    ask(vehicle, SET_INTERVAL, POSITION_ID, 20_000)
    assert ask(vehicle, SET_INTERVAL, POSITION_ID, -1) == (ACCEPTED, [])
    assert vehicle.telemetry_period is None and interval_of(vehicle) == -1
    assert ask(vehicle, SET_INTERVAL, POSITION_ID, 0) == (ACCEPTED, [])
    assert vehicle.telemetry_period == 0.5 and interval_of(vehicle) == 500_000


@pytest.mark.parametrize(
    ("msgid", "interval_us", "reason"),
    [
        (POSITION_ID, 10, "interval 10.0 us"),
        (POSITION_ID, 9_999, "interval 9999.0 us"),
        (POSITION_ID, -2, "interval -2.0 us"),
        (POSITION_ID, math.nan, "interval not finite"),
        (math.inf, 20_000, "interval not finite"),
    ],
)
def test_a_message_interval_below_10_ms_or_not_finite_is_denied(msgid, interval_us, reason):
    vehicle = make()
    result, replies = ask(vehicle, SET_INTERVAL, msgid, interval_us)
    assert result == DENIED and texts(replies) == [f"command refused: {reason}"]
    assert vehicle.telemetry_period == 0.1
    assert vehicle.refused == {"command": 1}


def test_intervals_of_other_messages_cannot_be_set_and_read_as_fixed_or_not_available():
    vehicle = make()
    assert ask(vehicle, SET_INTERVAL, dialect.MAVLINK_MSG_ID_HEARTBEAT, 1e6) == (UNSUPPORTED, [])
    assert vehicle.telemetry_period == 0.1
    assert interval_of(vehicle, dialect.MAVLINK_MSG_ID_HEARTBEAT) == 1_000_000
    assert interval_of(vehicle, 74) == 0  # VFR_HUD: not available
    assert ask(vehicle, GET_INTERVAL, math.nan)[0] == DENIED


def test_message_intervals_that_would_not_fit_the_answer_are_denied():
    # MESSAGE_INTERVAL.interval_us is an int32 and message_id a uint16; send() packs every reply.
    vehicle = make()
    result, replies = ask(vehicle, SET_INTERVAL, POSITION_ID, 3e9)
    assert result == DENIED and texts(replies)
    assert vehicle.telemetry_period == 0.1
    assert ask(vehicle, GET_INTERVAL, 70_000)[0] == DENIED
    assert ask(vehicle, SET_INTERVAL, POSITION_ID, 2e9)[0] == ACCEPTED  # exact in float32
    assert interval_of(vehicle, POSITION_ID) == 2_000_000_000


def data_stream(target: int, stream: int, rate: int, start_stop: int = 1):
    return dialect.MAVLink_request_data_stream_message(target, 0, stream, rate, start_stop)


def test_request_data_stream_sets_the_telemetry_rate_as_mavproxy_asks():
    vehicle = make()
    assert send(vehicle, data_stream(1, dialect.MAV_DATA_STREAM_ALL, 4)) == []
    assert interval_of(vehicle) == 250_000
    send(vehicle, data_stream(1, dialect.MAV_DATA_STREAM_POSITION, 5))
    assert vehicle.telemetry_period == 0.2
    send(vehicle, data_stream(1, dialect.MAV_DATA_STREAM_POSITION, 0))  # rate 0: keep the rate
    assert vehicle.telemetry_period == 0.2
    send(vehicle, data_stream(1, dialect.MAV_DATA_STREAM_ALL, 4, start_stop=0))
    assert vehicle.telemetry_period is None and interval_of(vehicle) == -1


def test_request_data_stream_for_other_streams_or_systems_is_ignored():
    vehicle = make()
    send(vehicle, data_stream(1, dialect.MAV_DATA_STREAM_EXTRA1, 50))
    send(vehicle, data_stream(2, dialect.MAV_DATA_STREAM_ALL, 50))
    assert vehicle.telemetry_period == 0.1
    send(vehicle, data_stream(0, dialect.MAV_DATA_STREAM_ALL, 50))  # broadcast
    assert vehicle.telemetry_period == 0.02


# -- arming and modes ----------------------------------------------------------------------------


def test_arming_and_disarming_are_acknowledged_and_shown_in_the_heartbeat():
    vehicle = make()
    assert ask(vehicle, ARM, 1.0) == (ACCEPTED, [])
    beat = vehicle.heartbeat()
    assert vehicle.armed and beat.base_mode & ARMED_FLAG
    assert beat.base_mode & dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert beat.system_status == dialect.MAV_STATE_ACTIVE
    assert ask(vehicle, ARM, 0.0) == (ACCEPTED, [])
    beat = vehicle.heartbeat()
    assert not vehicle.armed and not beat.base_mode & ARMED_FLAG
    assert beat.system_status == dialect.MAV_STATE_STANDBY
    assert vehicle.report()["armed"] is False


def test_a_mode_is_acknowledged_and_shown_as_custom_mode():
    vehicle = make()
    assert ask(vehicle, SET_MODE, 1, 4) == (ACCEPTED, [])
    assert vehicle.custom_mode == 4 and vehicle.heartbeat().custom_mode == 4
    assert ask(vehicle, SET_MODE, 1, 2**24) == (ACCEPTED, [])
    assert vehicle.heartbeat().custom_mode == 2**24


@pytest.mark.parametrize(
    ("cmd", "p1", "p2", "reason"),
    [
        (ARM, math.nan, 0.0, "arm/disarm param1 nan"),
        (ARM, 2.0, 0.0, "arm/disarm param1 2.0"),
        (ARM, -1.0, 0.0, "arm/disarm param1 -1.0"),
        (SET_MODE, 1, math.inf, "mode inf"),
        (SET_MODE, 1, -1.0, "mode -1.0"),
        (SET_MODE, 1, 1.5, "mode 1.5"),
    ],
)
def test_nonsense_arm_or_mode_parameters_are_denied_with_statustext(cmd, p1, p2, reason):
    vehicle = arm(make())
    ask(vehicle, SET_MODE, 1, 3)
    result, replies = ask(vehicle, cmd, p1, p2)
    assert result == DENIED and texts(replies) == [f"command refused: {reason}"]
    assert vehicle.armed and vehicle.custom_mode == 3
    assert vehicle.refused == {"command": 1}


def test_commands_to_another_system_are_ignored_and_broadcast_ones_answered():
    vehicle = make(1)
    assert send(vehicle, command(2, ARM, 1.0)) == []
    assert not vehicle.armed and vehicle.commands == {}
    [ack] = send(vehicle, command(0, ARM, 1.0))
    assert ack.result == ACCEPTED and vehicle.armed


def test_the_ack_goes_to_the_system_and_component_that_asked():
    [ack] = make().receive(wire(command(1, ARM, 1.0), 254, 42), 0.0)
    assert (ack.target_system, ack.target_component) == (254, 42)


# -- setpoints -----------------------------------------------------------------------------------


@pytest.mark.parametrize("yaw", [None, 0.5], ids=["mask-3576", "mask-2552"])
def test_a_setpoint_becomes_the_goal_announced_pending_then_echoed(yaw):
    vehicle = make()
    setpoint = position_target(1, 40.0, 60.0, yaw=yaw)
    assert setpoint.type_mask == (3576 if yaw is None else 2552)
    state, echo = send(vehicle, setpoint, now=1.5)
    assert state.flags == StateFlag.PENDING | StateFlag.HAS_GOAL
    assert (state.next_x, state.next_y, state.phase) == (*START, 0)
    assert echo.get_type() == "POSITION_TARGET_LOCAL_NED"
    assert (echo.x, echo.y, echo.type_mask) == (40.0, 60.0, setpoint.type_mask)
    assert echo.coordinate_frame == dialect.MAV_FRAME_LOCAL_NED and echo.time_boot_ms == 1500
    assert echo.yaw == pytest.approx(yaw or 0.0)
    assert vehicle.goal.target == (40.0, 60.0) and vehicle.goal.phase == 0
    assert types(send(vehicle, setpoint)) == ["POSITION_TARGET_LOCAL_NED"]  # same goal: echo only


@pytest.mark.parametrize("yaw", [None, 0.5], ids=["mask-3576", "mask-2552"])
def test_armed_it_flies_to_the_setpoint_one_slot_at_a_time(yaw):
    goal = (40.0, 60.0) if yaw is None else (-30.0, 5.0)
    vehicle = arm(make())
    send(vehicle, position_target(1, *goal, yaw=yaw))
    states = fly(vehicle, 60)
    assert [s.slot for s in states] == list(range(60))
    for before, after in pairwise(states):
        assert (after.x, after.y) == (before.next_x, before.next_y)
    steps = [distance((s.x, s.y), (s.next_x, s.next_y)) for s in states]
    assert max(steps) <= RULE.u_max + 1e-9 and steps[0] > 0
    assert distance(vehicle.position, goal) < 2 * RING
    assert states[-1].flags == StateFlag.HAS_GOAL | StateFlag.SETTLED
    assert vehicle.report()["refused"] == {}


def test_telemetry_carries_the_last_slots_velocity():
    vehicle = arm(make(slot_rate=10.0))
    send(vehicle, position_target(1, 40.0, 60.0))
    state = vehicle.decide(0.0)
    position = vehicle.telemetry(0.05)
    assert (position.x, position.y) == (state.next_x, state.next_y) == tuple(vehicle.position)
    assert position.vx == pytest.approx((state.next_x - state.x) * 10.0)
    assert position.vy == pytest.approx((state.next_y - state.y) * 10.0)


def test_disarmed_it_keeps_the_goal_but_does_not_move():
    vehicle = make()
    send(vehicle, position_target(1, 40.0, 60.0))
    states = fly(vehicle, 5)
    assert {(s.next_x, s.next_y) for s in states} == {START}
    assert {s.flags for s in states} == {StateFlag.HAS_GOAL}
    assert vehicle.slot == 5 and tuple(vehicle.position) == START


def test_armed_without_a_goal_it_stays_and_says_it_has_none():
    vehicle = arm(make())
    states = fly(vehicle, 3)
    assert {(s.next_x, s.next_y, s.flags) for s in states} == {(*START, 0)}


def setpoint_with(**fields):
    setpoint = position_target(1, 5.0, 5.0)
    for name, value in fields.items():
        setattr(setpoint, name, value)
    return setpoint


@pytest.mark.parametrize(
    ("setpoint", "reason"),
    [
        (setpoint_with(x=math.nan), "not a finite position"),
        (setpoint_with(z=math.inf), "not a finite position"),
        (setpoint_with(yaw=math.nan), "not a finite position"),
        (setpoint_with(x=60.0, y=0.0), "(60.0, 0.0) outside the fence"),
        (setpoint_with(x=0.0, y=-50.5), "(0.0, -50.5) outside the fence"),
        (setpoint_with(type_mask=3527), "type_mask 3527"),  # velocity
        (setpoint_with(coordinate_frame=dialect.MAV_FRAME_BODY_NED), "frame 8"),
    ],
    ids=["nan", "inf-z", "nan-yaw", "outside-x", "outside-y", "velocity-mask", "body-frame"],
)
def test_setpoints_it_cannot_fly_are_refused_with_statustext(setpoint, reason):
    vehicle = arm(make(fence=SMALL_ARENA))
    replies = send(vehicle, setpoint)
    assert types(replies) == ["STATUSTEXT"]  # no pending state, no echo
    assert texts(replies)[0].startswith(f"setpoint refused: {reason}")
    assert vehicle.goal is None and vehicle.refused == {"setpoint": 1}
    fly(vehicle, 3)
    assert vehicle.report()["position"] == list(START)


def test_a_setpoint_on_the_arena_edge_is_taken():
    vehicle = make(fence=SMALL_ARENA)
    assert types(send(vehicle, position_target(1, 50.0, -50.0))) == [
        "FORMATION_STATE",
        "POSITION_TARGET_LOCAL_NED",
    ]


def test_setpoints_to_another_system_are_ignored_and_broadcast_ones_taken():
    vehicle = make(1)
    assert send(vehicle, position_target(2, 40.0, 60.0)) == []
    assert vehicle.goal is None and vehicle.refused == {}
    send(vehicle, position_target(0, 40.0, 60.0))
    assert vehicle.goal.target == (40.0, 60.0)


def test_a_newer_setpoint_replaces_the_goal():
    vehicle = arm(make())
    send(vehicle, position_target(1, 40.0, 60.0))
    fly(vehicle, 3)
    state, _ = send(vehicle, position_target(1, -30.0, 5.0))
    assert state.flags & StateFlag.PENDING
    assert (state.next_x, state.next_y) == pytest.approx(tuple(vehicle.position))
    fly(vehicle, 80)
    assert distance(vehicle.position, (-30.0, 5.0)) < 2 * RING


def test_with_latch_a_new_setpoint_releases_a_vehicle_held_at_its_goal():
    vehicle = arm(make(rule=RuleParams(latch=True)))
    send(vehicle, position_target(1, 20.0, 20.0))
    assert fly(vehicle, 20)[-1].flags & StateFlag.SETTLED
    send(vehicle, position_target(1, 40.0, 20.0))
    fly(vehicle, 30)
    assert distance(vehicle.position, (40.0, 20.0)) < 2 * RING


# -- FORMATION_FOLLOW ----------------------------------------------------------------------------


def test_a_follow_order_is_announced_with_a_pending_state_of_its_phase():
    vehicle = make(2)
    [state] = send(vehicle, follow(2, 1, -20.0, 0.0, phase=3))
    assert state.flags == StateFlag.PENDING | StateFlag.HAS_GOAL and state.phase == 3
    assert send(vehicle, follow(2, 1, -20.0, 0.0, phase=3)) == []  # the same order again


def test_a_follower_keeps_its_offset_to_the_relayed_reference():
    leader = arm(Vehicle(VehicleConfig(sysid=1, start=(0.0, 0.0)), 0.0))
    follower = arm(Vehicle(VehicleConfig(sysid=2, start=(60.0, -40.0)), 0.0))
    send(leader, position_target(1, 30.0, 30.0))
    send(follower, follow(2, 1, -20.0, 0.0))
    for k in range(100):
        now = k * leader.slot_period
        led = wire(leader.decide(now), 1, VEHICLE_COMPID)
        send(follower, led, now, source=1)  # the GCS relays the leader's state
        followed = wire(follower.decide(now), 2, VEHICLE_COMPID)
        send(leader, followed, now, source=2)
    assert distance((led.next_x, led.next_y), (30.0, 30.0)) < 2 * RING
    assert distance((followed.next_x, followed.next_y), (led.next_x - 20.0, led.next_y)) < 2 * RING
    assert followed.phase == 1 and followed.flags == StateFlag.HAS_GOAL | StateFlag.SETTLED
    assert follower.refused == {} and leader.refused == {}


def test_a_follow_order_with_no_reference_is_an_absolute_goal():
    vehicle = arm(make(2))
    send(vehicle, follow(2, 0, 40.0, 60.0))
    states = fly(vehicle, 60)
    assert distance(vehicle.position, (40.0, 60.0)) < 2 * RING
    assert not any(s.flags & StateFlag.REFERENCE_STALE for s in states)


def test_without_its_references_state_it_waits_and_says_the_reference_is_stale():
    vehicle = arm(make(2))
    send(vehicle, follow(2, 1, -20.0, 0.0))
    states = fly(vehicle, 3)
    assert {s.flags for s in states} == {StateFlag.HAS_GOAL | StateFlag.REFERENCE_STALE}
    assert tuple(vehicle.position) == START


def test_in_real_time_a_reference_state_a_period_old_is_stale_and_too_stale_it_waits():
    vehicle = arm(make(2))
    send(vehicle, follow(2, 1, -20.0, 0.0))
    send(vehicle, state_of(60.0, 20.0), now=10.0, source=1)
    fresh, old, too_old = (
        vehicle.decide(10.0 + periods * vehicle.slot_period)
        for periods in (0.5, RULE.stale_slots + 0.5, RULE.stale_slots + 1.5)
    )
    assert not fresh.flags & StateFlag.REFERENCE_STALE and fresh.next_x > fresh.x
    assert old.flags & StateFlag.REFERENCE_STALE
    assert old.next_x > old.x  # it keeps flying toward the last position it knows
    assert too_old.flags & StateFlag.REFERENCE_STALE and too_old.next_x == too_old.x


def test_in_lockstep_a_reference_state_is_fresh_only_if_relayed_since_the_last_decision():
    vehicle = arm(make(2, lockstep=True))
    send(vehicle, follow(2, 1, -20.0, 0.0))
    send(vehicle, state_of(60.0, 20.0), source=1)
    [first] = send(vehicle, tick(0), now=100.0)  # time does not matter in lockstep
    [second] = send(vehicle, tick(1))
    send(vehicle, state_of(60.0, 20.0), source=1)
    [third] = send(vehicle, tick(2))
    stale = [bool(s.flags & StateFlag.REFERENCE_STALE) for s in (first, second, third)]
    assert stale == [False, True, False]


def test_an_order_of_an_older_phase_is_refused_and_one_of_the_same_or_newer_taken():
    vehicle = make(2)
    send(vehicle, follow(2, 1, -20.0, 0.0, phase=2))
    assert send(vehicle, follow(2, 1, 50.0, 50.0, phase=1)) == []
    assert vehicle.goal.target == (-20.0, 0.0) and vehicle.refused == {"stale phase": 1}
    [same] = send(vehicle, follow(2, 3, 5.0, 0.0, phase=2))
    assert same.phase == 2 and vehicle.goal.reference == 3
    [newer] = send(vehicle, follow(2, 1, 5.0, 0.0, phase=4))
    assert newer.phase == 4 and vehicle.newest_phase == 4


def test_a_tick_of_a_newer_phase_makes_older_orders_stale():
    vehicle = make(2, lockstep=True)
    send(vehicle, tick(0, phase=5))
    assert send(vehicle, follow(2, 1, -20.0, 0.0, phase=4)) == []
    assert vehicle.goal is None and vehicle.refused == {"stale phase": 1}


def test_orders_from_a_vehicle_are_refused():
    vehicle = make(2)
    assert send(vehicle, follow(2, 1, -20.0, 0.0), source=3) == []
    assert vehicle.goal is None and vehicle.refused == {"order from a vehicle": 1}


@pytest.mark.parametrize(
    ("order", "reason"),
    [
        (follow(2, 2, -20.0, 0.0, phase=2), "reference 2"),
        (follow(2, 251, -20.0, 0.0, phase=2), "reference 251"),
        (follow(2, 1, math.nan, 0.0, phase=2), "offset not finite"),
        (follow(2, 1, 0.0, -math.inf, phase=2), "offset not finite"),
        (follow(2, 0, 60.0, 0.0, phase=2), "goal outside the fence"),
    ],
    ids=["itself", "not-a-vehicle", "nan", "inf", "outside"],
)
def test_follow_orders_it_cannot_fly_are_refused_with_statustext(order, reason):
    vehicle = make(2, fence=SMALL_ARENA)
    replies = send(vehicle, order)
    assert texts(replies) == [f"follow refused: {reason}"] and len(replies) == 1
    assert vehicle.goal is None and vehicle.refused == {"follow": 1}
    [taken] = send(vehicle, follow(2, 1, 60.0, 0.0, phase=1))  # a refused phase counts for nothing
    assert taken.phase == 1


def test_follow_orders_to_another_system_or_to_all_are_ignored():
    vehicle = make(2)
    assert send(vehicle, follow(3, 1, -20.0, 0.0)) == []
    assert send(vehicle, follow(0, 1, -20.0, 0.0)) == []
    assert vehicle.goal is None and vehicle.refused == {}


# -- relayed states and neighbours ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("state", "source", "reason"),
    [
        (state_of(30.0, 30.0), GCS_SYSID, "state from a non-vehicle"),
        (state_of(30.0, 30.0), 251, "state from a non-vehicle"),
        (state_of(math.nan, 30.0), 1, "state not finite"),
        (state_of(30.0, math.inf), 1, "state not finite"),
    ],
    ids=["gcs", "251", "nan", "inf"],
)
def test_states_from_non_vehicles_or_not_finite_are_refused_and_not_used(state, source, reason):
    vehicle = arm(make(2))
    send(vehicle, follow(2, 1, -20.0, 0.0))
    assert send(vehicle, state, source=source) == []
    assert vehicle.refused == {reason: 1}
    assert vehicle.decide(0.0).flags & StateFlag.REFERENCE_STALE  # nothing of 1 is known
    assert tuple(vehicle.position) == START


def test_its_own_relayed_state_is_ignored():
    vehicle = arm(make(1))
    send(vehicle, position_target(1, 40.0, 20.0))
    assert send(vehicle, state_of(*START), source=1) == []
    state = vehicle.decide(0.0)  # taken as a neighbour where it is, it would have to wait
    assert not state.flags & StateFlag.WAITING and state.next_x > START[0]
    assert vehicle.refused == {}


@pytest.mark.parametrize(
    ("flags", "decided_at", "waits"),
    [(0, 0.0, True), (StateFlag.SETTLED, 0.0, False), (0, 1.0, False)],
    ids=["fresh", "settled", "stale"],
)
def test_a_neighbour_with_the_right_of_way_makes_it_wait_unless_settled_or_stale(
    flags, decided_at, waits
):
    vehicle = arm(make(5, rule=RuleParams(give_way=0.0)))  # giving way would back it off
    send(vehicle, position_target(5, 100.0, 20.0))
    send(vehicle, state_of(START[0] + 7.0, START[1], flags), source=1)
    state = vehicle.decide(decided_at)
    assert bool(state.flags & StateFlag.WAITING) == waits
    assert (tuple(vehicle.position) == START) == waits


# -- lockstep ticks ------------------------------------------------------------------------------


def test_in_lockstep_it_decides_only_on_ticks():
    vehicle = arm(make(lockstep=True))
    send(vehicle, position_target(1, 50.0, 20.0), now=5.0)
    send(vehicle, heartbeat(dialect.MAV_TYPE_GCS), now=50.0)
    send(vehicle, state_of(30.0, 30.0), now=55.0, source=2)
    assert vehicle.slot == 0 and vehicle.last_state.flags & StateFlag.PENDING
    [decided] = send(vehicle, tick(0), now=60.0)
    assert decided.slot == 0 and not decided.flags & StateFlag.PENDING
    assert decided.next_x > START[0] and (decided.x, decided.y) == START
    assert vehicle.slot == 1


def test_a_repeated_tick_gets_the_last_decision_again():
    vehicle = arm(make(lockstep=True))
    send(vehicle, position_target(1, 50.0, 20.0))
    decided = [s for slot in (0, 0, 1, 7) for s in send(vehicle, tick(slot))]
    assert [s.slot for s in decided] == [0, 0, 1, 7]
    assert decided[1].to_dict() == decided[0].to_dict()
    assert (decided[2].x, decided[2].y) == (decided[0].next_x, decided[0].next_y)  # no extra move
    assert vehicle.slot == 8


def test_a_repeated_tick_after_a_new_goal_repeats_the_decision_not_the_pending_state():
    vehicle = arm(make(lockstep=True))
    send(vehicle, position_target(1, 50.0, 20.0))
    [decided] = send(vehicle, tick(0))
    send(vehicle, position_target(1, -30.0, 5.0))
    [again] = send(vehicle, tick(0))
    assert again.to_dict() == decided.to_dict()
    assert vehicle.last_state.flags & StateFlag.PENDING


def test_ticks_from_a_vehicle_or_in_real_time_are_refused_and_counted():
    lockstep = arm(make(lockstep=True))
    assert send(lockstep, tick(0), source=3) == []
    assert lockstep.slot == 0 and lockstep.refused == {"tick from a vehicle": 1}
    real_time = arm(make())
    assert send(real_time, tick(0)) == []
    assert real_time.slot == 0 and real_time.refused == {"tick in real time": 1}


def clock(slot_rate: float):
    return dialect.MAVLink_formation_clock_message(slot_rate)


def test_in_real_time_it_decides_at_the_pace_its_station_sends():
    vehicle = arm(make(slot_rate=6.0))
    assert send(vehicle, clock(1.5)) == []
    assert vehicle.slot_rate == 1.5 and vehicle.slot_period == pytest.approx(1 / 1.5)
    send(vehicle, position_target(1, 400.0, 20.0))
    state = vehicle.decide(0.0)
    assert vehicle.velocity[0] == pytest.approx(1.5 * (state.next_x - state.x))


@pytest.mark.parametrize(("rate", "follows"), [(6.0, False), (1.5, True)])
def test_a_reference_state_1_s_old_is_six_slots_old_at_6_a_second_and_one_at_1_5(rate, follows):
    """Too stale beyond 3 slots: at the station's slower pace the same second is fewer slots."""
    vehicle = arm(make(slot_rate=6.0))
    send(vehicle, clock(rate))
    send(vehicle, follow(1, 2, 100.0, 0.0))
    send(vehicle, state_of(40.0, 20.0), now=0.0, source=2)
    assert moves(vehicle, 1.0) == follows


@pytest.mark.parametrize("rate", [0.0, -1.0, math.nan, math.inf, 101.0])
def test_a_pace_that_is_no_rate_is_refused_with_a_statustext(rate):
    vehicle = arm(make(slot_rate=6.0))
    assert texts(send(vehicle, clock(rate))) == [f"clock refused: slot rate {rate:g} Hz"]
    assert vehicle.slot_rate == 6.0


def test_a_pace_from_a_vehicle_or_in_lockstep_is_ignored_and_counted():
    real_time = arm(make(slot_rate=6.0))
    assert send(real_time, clock(2.0), source=3) == []
    assert real_time.slot_rate == 6.0 and real_time.refused == {"clock from a vehicle": 1}
    lockstep = arm(make(lockstep=True))
    assert send(lockstep, clock(2.0)) == []
    assert lockstep.step_period is None and lockstep.refused == {"clock in lockstep": 1}


# -- the failsafe --------------------------------------------------------------------------------
# Defaults: hold after 3 s without a GCS, land 10 s later; hold after 1 s without setpoints.

FAR = (400.0, 20.0)
GCS_BEAT = heartbeat(dialect.MAV_TYPE_GCS)
HOLDING = "failsafe: no GCS for 3.0 s, holding"


def flying(**config) -> Vehicle:
    """Armed at 0 s and ordered by FORMATION_FOLLOW to a far fixed goal (no setpoints to time)."""
    vehicle = arm(make(**config))
    send(vehicle, follow(1, 0, *FAR))
    return vehicle


def told(replies: list) -> list[tuple[str, int]]:
    """(text, severity) of the STATUSTEXTs, as the GCS receives them."""
    received = [wire(m, 1, VEHICLE_COMPID) for m in replies if m.get_type() == "STATUSTEXT"]
    return [(m.text, m.severity) for m in received]


def moves(vehicle: Vehicle, now: float) -> bool:
    state = vehicle.decide(now)
    return (state.next_x, state.next_y) != (state.x, state.y)


def held_at(now: float, **config) -> Vehicle:
    """A flying vehicle whose GCS fell silent after 0 s, held from `now` on."""
    vehicle = flying(**config)
    assert told(vehicle.watchdog(now)) == [(HOLDING, dialect.MAV_SEVERITY_WARNING)]
    return vehicle


def test_without_a_gcs_for_gcs_timeout_it_holds_and_says_so():
    vehicle = flying()
    assert vehicle.watchdog(3.0) == [] and moves(vehicle, 3.0)
    assert told(vehicle.watchdog(3.01)) == [(HOLDING, dialect.MAV_SEVERITY_WARNING)]
    state = vehicle.decide(3.1)
    assert (state.next_x, state.next_y) == (state.x, state.y)
    assert state.flags == StateFlag.HAS_GOAL | StateFlag.FAILSAFE
    assert vehicle.telemetry(3.1).vx == 0.0 and vehicle.armed
    beat = vehicle.heartbeat()
    assert beat.system_status == dialect.MAV_STATE_CRITICAL and beat.base_mode & ARMED_FLAG


def test_held_it_stays_put_and_says_so_once():
    vehicle = held_at(3.01)
    at = tuple(vehicle.position)
    times = [3.01 + k * vehicle.slot_period for k in range(1, 60)]  # up to 12.8 s
    assert [m for t in times for m in vehicle.watchdog(t)] == []
    assert not any(moves(vehicle, t) for t in times)
    assert tuple(vehicle.position) == at and vehicle.armed


def test_a_gcs_heartbeat_alone_keeps_it_out_of_failsafe():
    vehicle = flying()
    for second in range(1, 30):
        send(vehicle, GCS_BEAT, now=float(second))
        assert vehicle.watchdog(second + 0.99) == []
    assert vehicle.failsafe.holding is None and moves(vehicle, 29.99)


def test_another_vehicles_own_frames_do_not_count_as_a_gcs():
    vehicle = flying()
    send(vehicle, make(3).heartbeat(), now=2.5, source=3)  # a quadrotor's beat
    assert told(vehicle.watchdog(3.01)) == [(HOLDING, dialect.MAV_SEVERITY_WARNING)]
    assert vehicle.stations == set()


def test_a_state_relayed_by_the_station_counts_as_the_station_being_there():
    """Vehicles have no link to one another: a state that reached one was relayed by a station,
    however busy that station is with anything else."""
    vehicle = flying()
    for second in range(1, 10):
        send(vehicle, state_of(300.0, 300.0), now=float(second), source=2)
        assert vehicle.watchdog(second + 0.99) == []
    assert vehicle.failsafe.holding is None and vehicle.stations == set()


MAVSDK_SYSID = 245
"""MAVSDK's default system id, inside the vehicles' 1..250."""


def test_a_gcs_is_known_by_its_heartbeat_whatever_its_system_id():
    vehicle = arm(make())
    send(vehicle, GCS_BEAT, now=0.5, source=MAVSDK_SYSID)
    for k in range(1, 60):  # setpoints at 5 Hz for 12 s: past the GCS timeout and land-after
        now = 0.5 + k / 5
        send(vehicle, position_target(1, *FAR), now=now, source=MAVSDK_SYSID)
        assert vehicle.watchdog(now + 0.01) == [], now
    assert vehicle.stations == {MAVSDK_SYSID} and vehicle.failsafe.holding is None
    assert vehicle.armed and moves(vehicle, 12.5)


def test_orders_and_ticks_from_a_system_that_beats_as_a_gcs_are_taken():
    vehicle = arm(make(lockstep=True))
    send(vehicle, follow(1, 0, *FAR), now=0.1, source=MAVSDK_SYSID)
    assert vehicle.refused["order from a vehicle"] == 1 and vehicle.goal is None
    send(vehicle, GCS_BEAT, now=0.2, source=MAVSDK_SYSID)
    send(vehicle, follow(1, 0, *FAR), now=0.3, source=MAVSDK_SYSID)
    assert vehicle.goal is not None and vehicle.goal.target == FAR
    decided = send(vehicle, tick(0, phase=1), now=0.4, source=MAVSDK_SYSID)
    assert types(decided) == ["FORMATION_STATE"] and vehicle.refused["tick from a vehicle"] == 0
    send(vehicle, state_of(300.0, 300.0), now=0.5, source=MAVSDK_SYSID)
    assert vehicle.refused["state from a non-vehicle"] == 1


@pytest.mark.parametrize(
    "order",
    [follow(1, 0, *FAR), follow(1, 0, 300.0, 300.0, phase=2), position_target(1, *FAR)],
    ids=["same-follow", "new-follow", "setpoint"],
)
def test_a_gcs_back_resumes_it_with_its_next_order_even_the_same_one(order):
    vehicle = held_at(3.01)
    send(vehicle, GCS_BEAT, now=5.0)  # heard, but no order yet: it still holds
    assert vehicle.watchdog(5.5) == [] and not moves(vehicle, 5.5)
    replies = send(vehicle, order, now=6.0)
    assert told(replies) == [("failsafe: GCS back, resuming", dialect.MAV_SEVERITY_INFO)]
    assert replies[0].get_type() == "STATUSTEXT"
    assert vehicle.watchdog(6.1) == [] and moves(vehicle, 6.1)
    assert not vehicle.last_state.flags & StateFlag.FAILSAFE
    assert vehicle.heartbeat().system_status == dialect.MAV_STATE_ACTIVE


def test_an_order_from_a_vehicle_id_while_the_gcs_is_silent_does_not_resume_it():
    vehicle = held_at(3.01)
    assert told(send(vehicle, position_target(1, *FAR), now=4.0, source=5)) == []
    assert vehicle.failsafe.holding is not None and not moves(vehicle, 4.1)


def test_a_gcs_silent_for_land_after_more_seconds_lands_it():
    vehicle = held_at(3.01)
    assert vehicle.watchdog(13.0) == []
    landed = [wire(m, 1, VEHICLE_COMPID) for m in vehicle.watchdog(13.01)]
    assert types(landed) == ["STATUSTEXT", "HEARTBEAT", "EXTENDED_SYS_STATE"]  # disarmed first
    assert told(landed) == [("failsafe: landed", dialect.MAV_SEVERITY_WARNING)]
    assert not landed[1].base_mode & ARMED_FLAG
    assert landed[1].system_status == dialect.MAV_STATE_STANDBY
    assert landed[2].landed_state == dialect.MAV_LANDED_STATE_ON_GROUND
    assert not vehicle.armed and vehicle.report()["armed"] is False


def test_landed_it_stays_down_until_armed_again_and_then_flies_with_a_failsafe():
    vehicle = held_at(3.01)
    vehicle.watchdog(13.01)
    at = tuple(vehicle.position)
    send(vehicle, GCS_BEAT, now=14.0)
    assert told(send(vehicle, follow(1, 0, *FAR, phase=2), now=14.0)) == []  # nothing to resume
    assert [m for t in (14.5, 20.0, 40.0) for m in vehicle.watchdog(t)] == []
    assert not moves(vehicle, 40.0) and tuple(vehicle.position) == at
    assert ask(vehicle, ARM, 1.0, now=50.0) == (ACCEPTED, [])
    assert vehicle.extended_state().landed_state == dialect.MAV_LANDED_STATE_IN_AIR
    assert vehicle.watchdog(53.0) == [] and moves(vehicle, 53.0)
    assert told(vehicle.watchdog(53.01)) == [(HOLDING, dialect.MAV_SEVERITY_WARNING)]


def test_disarming_ends_a_hold_and_a_disarmed_vehicle_has_no_failsafe():
    vehicle = held_at(3.01)
    assert ask(vehicle, ARM, 0.0, now=4.0) == (ACCEPTED, [])
    assert vehicle.failsafe.holding is None
    assert vehicle.heartbeat().system_status == dialect.MAV_STATE_STANDBY
    assert vehicle.watchdog(100.0) == [] and not vehicle.armed


def test_setpoints_that_stop_for_setpoint_timeout_hold_it_until_the_next_one():
    vehicle = arm(make())
    send(vehicle, position_target(1, *FAR), now=0.0)
    send(vehicle, GCS_BEAT, now=0.9)  # the GCS is there: only the stream stopped
    assert vehicle.watchdog(1.0) == [] and moves(vehicle, 1.0)
    hold = ("failsafe: no setpoint for 1.0 s, holding", dialect.MAV_SEVERITY_WARNING)
    assert told(vehicle.watchdog(1.01)) == [hold]
    assert vehicle.decide(1.1).flags == StateFlag.HAS_GOAL | StateFlag.FAILSAFE
    assert vehicle.watchdog(1.5) == [] and not moves(vehicle, 1.5)
    replies = send(vehicle, position_target(1, *FAR), now=2.0)
    assert types(replies) == ["STATUSTEXT", "POSITION_TARGET_LOCAL_NED"]
    assert told(replies) == [("failsafe: setpoint back, resuming", dialect.MAV_SEVERITY_INFO)]
    assert moves(vehicle, 2.1)


def test_setpoints_streamed_as_the_station_streams_them_keep_it_flying():
    vehicle = arm(make())
    for k in range(100):  # 40 s at the station's ORDER_PERIOD_S = 0.4
        now = 0.4 * k
        send(vehicle, position_target(1, *FAR), now=now)
        assert vehicle.watchdog(now + 0.39) == []
        assert moves(vehicle, now + 0.39)


def test_a_follow_order_replaces_the_setpoint_stream_and_is_not_timed():
    vehicle = arm(make())
    send(vehicle, position_target(1, *FAR), now=0.0)
    send(vehicle, follow(1, 0, *FAR), now=0.5)
    for second in range(1, 10):
        send(vehicle, GCS_BEAT, now=float(second))
        assert vehicle.watchdog(second + 0.5) == []


def test_held_for_setpoints_then_without_a_gcs_it_says_so_and_lands():
    vehicle = arm(make())
    send(vehicle, position_target(1, *FAR), now=0.0)
    assert told(vehicle.watchdog(1.01))[0][0].startswith("failsafe: no setpoint")
    assert vehicle.watchdog(3.0) == []
    assert told(vehicle.watchdog(3.01)) == [(HOLDING, dialect.MAV_SEVERITY_WARNING)]
    assert told(vehicle.watchdog(13.01)) == [("failsafe: landed", dialect.MAV_SEVERITY_WARNING)]


def lockstep_run(watch: bool) -> tuple[list[dict], list[tuple[str, int]], Vehicle]:
    """A lockstep vehicle given one setpoint and ticked every 5 s by a GCS that sends nothing
    else; with `watch`, its failsafe is checked just before every tick."""
    vehicle = arm(make(lockstep=True))
    send(vehicle, position_target(1, *FAR))
    decided, said = [], []
    for slot in range(20):
        now = 5.0 * (slot + 1)
        if watch:
            said += told(vehicle.watchdog(now - 0.01))
        replies = send(vehicle, tick(slot), now=now)
        said += told(replies)
        decided.append(replies[-1].to_dict())
    return decided, said, vehicle


def test_in_lockstep_time_changes_no_decision_and_a_tick_resumes_a_hold():
    watched, said, vehicle = lockstep_run(watch=True)
    unwatched, _, _ = lockstep_run(watch=False)
    assert watched == unwatched  # no setpoint timeout, and each tick resumes before deciding
    back = ("failsafe: GCS back, resuming", dialect.MAV_SEVERITY_INFO)
    assert said == [(HOLDING, dialect.MAV_SEVERITY_WARNING), back] * 20
    assert not any(d["flags"] & StateFlag.FAILSAFE for d in watched) and vehicle.armed
    assert watched[-1]["next_x"] > watched[0]["x"] + 19 * RULE.u_max  # it flew every slot


def test_in_lockstep_the_gcs_heartbeat_keeps_it_out_of_failsafe_while_no_tick_comes():
    vehicle = arm(make(lockstep=True))
    send(vehicle, position_target(1, *FAR))
    for second in range(1, 30):  # a station waiting on a slow vehicle still beats at 1 Hz
        send(vehicle, GCS_BEAT, now=float(second))
        assert vehicle.watchdog(second + 0.99) == []


def test_extended_sys_state_is_in_the_air_while_armed_and_can_be_requested():
    vehicle = make()
    assert vehicle.extended_state().landed_state == dialect.MAV_LANDED_STATE_ON_GROUND
    arm(vehicle)
    result, [state] = ask(vehicle, REQUEST, dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    assert result == ACCEPTED and state.get_type() == "EXTENDED_SYS_STATE"
    assert state.landed_state == dialect.MAV_LANDED_STATE_IN_AIR
    assert state.vtol_state == dialect.MAV_VTOL_STATE_UNDEFINED
    assert interval_of(vehicle, dialect.MAVLINK_MSG_ID_EXTENDED_SYS_STATE) == 1_000_000


@pytest.mark.parametrize("option", ["--gcs-timeout", "--land-after", "--setpoint-timeout"])
@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_failsafe_timeouts_that_are_not_positive_and_finite_are_refused(option, value, capsys):
    assert main(["vehicle", "--sysid=1", f"{option}={value}"]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"formation vehicle: error: {option} must be a finite number")
    with pytest.raises(InputError):
        FailsafeTimes(**{option[2:].replace("-", "_") + "_s": float(value)})


# -- the clocks serve() keeps, on a fake link ----------------------------------------------------
# Periods and times are binary fractions (1/64 s, 0.25 s...), so the fake clock adds up exactly.

PEER = ("127.0.0.1", 14550)
POLL_S = 1e-3
"""A poll that does not wait still takes this long on the fake clock."""


class FakeLink:
    """What serve() uses of a Link. poll() moves the clock on to the next incoming message or
    to the end of its timeout instead of waiting; sent lists (time, message, address or None
    for a broadcast), timeouts what serve() polled with."""

    def __init__(self, incoming: list[tuple[float, object]]) -> None:
        self.now = 0.0
        self.incoming = sorted(incoming, key=lambda entry: entry[0])
        self.sent: list[tuple[float, object, tuple | None]] = []
        self.timeouts: list[float] = []

    def clock(self) -> float:
        return self.now

    def send(self, msg, *, to) -> None:
        self.sent.append((self.now, msg, None if to is EVERYONE else to))

    def send_batch(self, messages, *, to) -> None:
        for msg in messages:
            self.send(msg, to=to)

    def poll(self, timeout: float) -> list[Received]:
        self.timeouts.append(timeout)
        until = self.now + max(timeout, POLL_S)
        if self.incoming and self.incoming[0][0] <= until:
            at, msg = self.incoming.pop(0)
            self.now = max(self.now, at)
            return [Received(wire(msg), PEER, at)]
        self.now = until
        return []

    def sent_at(self, kind: str) -> list[tuple[float, object, tuple | None]]:
        return [(t, msg, addr) for t, msg, addr in self.sent if msg.get_type() == kind]


def run(vehicle: Vehicle, until: float, incoming=()) -> FakeLink:
    """serve() the vehicle on a FakeLink from time 0 until `until`; the link."""
    link = FakeLink(list(incoming))
    serve(vehicle, link, running=lambda: link.now < until, clock=link.clock)
    return link


def decisions(link: FakeLink) -> list[tuple[float, int, tuple | None]]:
    """(time, slot, address) of every decided (not PENDING) FORMATION_STATE it sent."""
    states = link.sent_at("FORMATION_STATE")
    return [(t, m.slot, addr) for t, m, addr in states if not m.flags & StateFlag.PENDING]


def test_serve_sends_telemetry_at_the_interval_asked_and_none_after_minus_one():
    vehicle = make(telemetry_rate=2.0, slot_rate=4.0)
    asked = (1.25, command(1, SET_INTERVAL, POSITION_ID, 15_625))  # 1/64 s
    stopped = (2.25, command(1, SET_INTERVAL, POSITION_ID, -1))
    link = run(vehicle, 3.5, [asked, stopped])
    times = [t for t, _, addr in link.sent_at("LOCAL_POSITION_NED") if addr is None]
    # 2 Hz until the one already due at 1.5 s, then 64 Hz until the stop
    assert times == pytest.approx([0.0, 0.5, 1.0] + [1.5 + k / 64 for k in range(48)])
    acks = [(m.result, addr) for _, m, addr in link.sent_at("COMMAND_ACK")]
    assert acks == [(ACCEPTED, PEER), (ACCEPTED, PEER)]


def test_serve_with_telemetry_off_still_waits_for_its_next_deadline():
    vehicle = make(slot_rate=4.0, telemetry_rate=8.0)
    link = run(vehicle, 2.0, [(0.5, command(1, SET_INTERVAL, POSITION_ID, -1))])
    assert not link.sent_at("LOCAL_POSITION_NED")[5:]
    assert 0.0 not in link.timeouts


def test_serve_beats_every_second_and_the_next_heartbeat_shows_arming():
    vehicle = make(slot_rate=4.0, telemetry_rate=8.0)
    link = run(vehicle, 3.5, [(0.5, command(1, ARM, 1.0))])
    beats = [(t, m.base_mode & ARMED_FLAG) for t, m, _ in link.sent_at("HEARTBEAT")]
    assert beats == [(0.0, 0), (1.0, ARMED_FLAG), (2.0, ARMED_FLAG), (3.0, ARMED_FLAG)]


def test_serve_decides_every_slot_period_in_real_time_and_broadcasts_it():
    vehicle = arm(make(slot_rate=4.0, telemetry_rate=8.0))
    link = run(vehicle, 2.125, [(0.0, position_target(1, 40.0, 60.0))])
    assert decisions(link) == [(0.25 * (k + 1), k, None) for k in range(8)]
    assert vehicle.slot == 8 and tuple(vehicle.position) != START


def test_serve_in_lockstep_decides_only_on_ticks_and_answers_them_to_the_sender():
    vehicle = arm(make(lockstep=True, telemetry_rate=8.0))
    link = run(vehicle, 3.0, [(1.0, position_target(1, 40.0, 60.0)), (2.0, tick(0))])
    assert decisions(link) == [(2.0, 0, PEER)]


def test_serve_holds_a_vehicle_whose_gcs_falls_silent_then_lands_it():
    vehicle = make(slot_rate=4.0, telemetry_rate=8.0)
    link = run(vehicle, 14.5, [(0.0, command(1, ARM, 1.0)), (0.0, follow(1, 0, *FAR))])
    [(held_s, hold, to_hold), (landed_s, landed, to_land)] = link.sent_at("STATUSTEXT")
    assert (wire(hold).text, wire(landed).text) == (HOLDING, "failsafe: landed")
    assert to_hold is to_land is None  # broadcast
    assert 3.0 < held_s <= 3.0 + 1 / 8 and 13.0 < landed_s <= 13.0 + 1 / 8  # telemetry's turns
    states = [(t, m) for t, m, _ in link.sent_at("FORMATION_STATE") if t > 0.0]
    assert all((m.x, m.y) != (m.next_x, m.next_y) for t, m in states if t <= 3.0)
    assert all((m.x, m.y) == (m.next_x, m.next_y) for t, m in states if t > 3.0)
    extended = [t for t, _, _ in link.sent_at("EXTENDED_SYS_STATE")]
    assert extended[:3] == [0.0, 1.0, 2.0]  # with every heartbeat
    for kind, armed in [
        ("HEARTBEAT", lambda m: bool(m.base_mode & ARMED_FLAG)),
        ("EXTENDED_SYS_STATE", lambda m: m.landed_state == dialect.MAV_LANDED_STATE_IN_AIR),
    ]:
        sent = [(t, armed(m)) for t, m, _ in link.sent_at(kind) if t > 0.0]
        assert [a for _, a in sent] == [t <= 13.0 for t, _ in sent], kind


def test_serve_counts_the_frames_that_queued_up_while_it_was_stalled():
    beats = [(float(t), GCS_BEAT) for t in range(1, 10)]
    link = FakeLink([(0.0, command(1, ARM, 1.0)), (0.0, follow(1, 0, *FAR)), *beats])
    stalls = []

    def running() -> bool:
        if link.now >= 2.0 and not stalls:  # the process stops for 4 s: beats queue up
            stalls.append(link.now)
            link.now += 4.0
        return link.now < 10.0

    vehicle = make(slot_rate=4.0, telemetry_rate=8.0)
    serve(vehicle, link, running=running, clock=link.clock)
    assert stalls and link.sent_at("STATUSTEXT") == [] and vehicle.failsafe.holding is None


def test_a_sigterm_that_lands_in_the_parser_still_stops_the_vehicle(monkeypatch, hub):
    """The parser's guard against untrusted bytes catches every Exception: the signal's Stopped
    must pass through it (before, a SIGTERM there was swallowed and the process flew on)."""
    parse = Parser.parse_char

    def signalled(self, data):
        signal.raise_signal(signal.SIGTERM)  # arrives while the frame is parsed
        return parse(self, data)

    config = VehicleConfig(sysid=1, start=START)
    link = open_link(config, f"udpout:127.0.0.1:{hub.port}")
    link.send(heartbeat(dialect.MAV_TYPE_QUADROTOR))
    assert hub.poll(TIMEOUT_S)  # the hub learns the vehicle's address
    hub.send(GCS_BEAT, to=1)
    before = signal.getsignal(signal.SIGTERM)
    with until_stopped():
        monkeypatch.setattr(Parser, "parse_char", signalled)
        link.poll(TIMEOUT_S)
        pytest.fail("the SIGTERM during parsing was swallowed")
    monkeypatch.undo()
    assert signal.getsignal(signal.SIGTERM) == before
    link.close()


# -- the operator's commands ---------------------------------------------------------------------

PAUSE = dialect.MAV_CMD_DO_PAUSE_CONTINUE


def test_paused_it_stays_put_until_continued_whatever_it_is_ordered():
    vehicle = flying()
    assert ask(vehicle, PAUSE, 0.0) == (ACCEPTED, [])
    at = tuple(vehicle.position)
    send(vehicle, follow(1, 0, 100.0, 100.0, phase=2), now=0.1)  # kept, not flown yet
    state = vehicle.decide(0.2)
    assert (state.next_x, state.next_y) == at and state.flags & StateFlag.PAUSED
    assert vehicle.armed and vehicle.failsafe.holding is None
    assert ask(vehicle, PAUSE, 1.0, now=0.3) == (ACCEPTED, [])
    assert not vehicle.decide(0.4).flags & StateFlag.PAUSED and moves(vehicle, 0.5)
    assert vehicle.goal.phase == 2


def test_pause_continue_takes_only_0_or_1():
    vehicle = flying()
    result, replies = ask(vehicle, PAUSE, 0.5)
    assert result == dialect.MAV_RESULT_DENIED and not vehicle.paused
    refusal = ("command refused: pause/continue param1 0.5", dialect.MAV_SEVERITY_WARNING)
    assert told(replies) == [refusal]


def test_told_to_land_it_is_down_and_disarmed_at_once_and_says_so():
    vehicle = flying()
    result, replies = ask(vehicle, dialect.MAV_CMD_NAV_LAND)
    assert result == ACCEPTED and not vehicle.armed
    assert told(replies) == [("landed", dialect.MAV_SEVERITY_INFO)]
    beat, landed = (m for m in replies if m.get_type() != "STATUSTEXT")
    assert not beat.base_mode & ARMED_FLAG
    assert landed.landed_state == dialect.MAV_LANDED_STATE_ON_GROUND


def test_a_forced_disarm_stops_it_in_a_pause_or_a_hold():
    vehicle = held_at(3.01)
    vehicle.paused = True
    assert ask(vehicle, ARM, 0.0, 21196.0, now=3.1) == (ACCEPTED, [])
    assert not vehicle.armed and not vehicle.paused and vehicle.failsafe.holding is None
