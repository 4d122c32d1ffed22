"""The vehicle process, driven by a ground-station Link in the test: what it announces, which
commands and setpoints it accepts or refuses, following a reference, lockstep ticks, bad input
and signing. Real child processes and real loopback sockets."""

from __future__ import annotations

import math
import os
import socket
import struct

import pytest
from harness import of_type, receive, vehicle_args

from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import position_target

KEY = "11" * 32
START = (10.0, 20.0)
PENDING = dialect.FORMATION_STATE_FLAGS_PENDING

pytestmark = pytest.mark.process


def start(spawn, hub: Link, sysid: int = 1, *extra: str):
    return spawn(*vehicle_args(sysid, hub.port, f"--start={START[0]},{START[1]}", *extra))


def command(sysid: int, cmd: int, p1: float = 0.0, p2: float = 0.0):
    return dialect.MAVLink_command_long_message(
        sysid, VEHICLE_COMPID, cmd, 0, p1, p2, 0, 0, 0, 0, 0
    )


def ack_of(hub: Link, sysid: int, msg, also: str | None = None):
    """Send a command; its COMMAND_ACK and (if asked) the first message of type `also`."""
    hub.send(msg, sysid=sysid)

    def done(got) -> bool:
        acks = [m for m in of_type(got, "COMMAND_ACK") if m.command == msg.command]
        return bool(acks) and (also is None or bool(of_type(got, also)))

    got = receive(hub, done)
    ack = next(m for m in of_type(got, "COMMAND_ACK") if m.command == msg.command)
    return (ack, of_type(got, also)[0]) if also else ack


def wait_found(hub: Link, sysid: int = 1) -> list:
    return receive(hub, lambda got: sysid in hub.peers and of_type(got, "FORMATION_STATE"))


def arm(hub: Link, sysid: int = 1) -> None:
    ack = ack_of(hub, sysid, command(sysid, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    assert ack.result == dialect.MAV_RESULT_ACCEPTED


def position_near(hub: Link, x: float, y: float, within: float, stream=None) -> tuple:
    """Wait until LOCAL_POSITION_NED is within `within` of (x, y); stream() is called meanwhile
    (a setpoint stream, as a GCS keeps one up)."""
    last = []

    def done(got) -> bool:
        if stream is not None:
            stream()
        positions = of_type(got[-20:], "LOCAL_POSITION_NED")
        last[:] = positions[-1:] or last
        return bool(last) and math.hypot(last[0].x - x, last[0].y - y) <= within

    receive(hub, done)
    return last[0].x, last[0].y


def test_it_announces_itself_as_a_quadrotor_with_a_pending_state_and_telemetry(spawn, hub):
    vehicle = start(spawn, hub, 7)
    got = receive(
        hub, lambda g: len(of_type(g, "LOCAL_POSITION_NED")) >= 3 and of_type(g, "HEARTBEAT")
    )
    beat = of_type(got, "HEARTBEAT")[0]
    assert beat.get_srcSystem() == 7 and beat.get_srcComponent() == VEHICLE_COMPID
    assert beat.type == dialect.MAV_TYPE_QUADROTOR
    assert beat.autopilot == dialect.MAV_AUTOPILOT_GENERIC
    assert not beat.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    state = of_type(got, "FORMATION_STATE")[0]
    assert state.flags & PENDING and state.slot == 0 and state.phase == 0
    assert (state.x, state.y) == (state.next_x, state.next_y) == START
    position = of_type(got, "LOCAL_POSITION_NED")[-1]
    assert (position.x, position.y, position.z) == (*START, 0.0)
    assert vehicle.report()["position"] == list(START)


def test_it_answers_what_mavsdk_and_mavproxy_ask_on_connecting(spawn, hub):
    start(spawn, hub)
    wait_found(hub)
    ack, version = ack_of(
        hub, 1, command(1, dialect.MAV_CMD_REQUEST_MESSAGE, 148), also="AUTOPILOT_VERSION"
    )
    assert ack.result == dialect.MAV_RESULT_ACCEPTED
    assert ack.target_system == GCS_SYSID and ack.target_component == GCS_COMPID
    assert version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & dialect.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    _, legacy = ack_of(
        hub, 1, command(1, dialect.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1), "AUTOPILOT_VERSION"
    )
    assert legacy.uid == 1
    for request in (
        command(1, dialect.MAV_CMD_GET_HOME_POSITION),
        command(1, dialect.MAV_CMD_REQUEST_MESSAGE, dialect.MAVLINK_MSG_ID_HOME_POSITION),
    ):
        _, home = ack_of(hub, 1, request, also="HOME_POSITION")
        assert (home.x, home.y, home.z) == (*START, 0.0)
    _, state = ack_of(
        hub, 1, command(1, dialect.MAV_CMD_REQUEST_MESSAGE, 54002), also="FORMATION_STATE"
    )
    assert state.flags & PENDING
    unknown = ack_of(hub, 1, command(1, dialect.MAV_CMD_REQUEST_MESSAGE, 33))
    assert unknown.result == dialect.MAV_RESULT_UNSUPPORTED
    nonsense = ack_of(hub, 1, command(1, dialect.MAV_CMD_NAV_TAKEOFF))
    assert nonsense.result == dialect.MAV_RESULT_UNSUPPORTED
    hub.send(dialect.MAVLink_request_data_stream_message(1, 1, 0, 4, 1), sysid=1)  # MAVProxy's
    _, interval = ack_of(
        hub, 1, command(1, dialect.MAV_CMD_GET_MESSAGE_INTERVAL, 32), also="MESSAGE_INTERVAL"
    )
    assert interval.interval_us == 250_000


def test_message_interval_sets_the_telemetry_rate(spawn, hub):
    start(spawn, hub, 1, "--telemetry-rate=2")
    wait_found(hub)
    interval = dialect.MAV_CMD_SET_MESSAGE_INTERVAL
    position_id = dialect.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert ack_of(hub, 1, command(1, interval, position_id, 20_000)).result == 0
    _, current = ack_of(
        hub, 1, command(1, dialect.MAV_CMD_GET_MESSAGE_INTERVAL, position_id), "MESSAGE_INTERVAL"
    )
    assert current.interval_us == 20_000
    got = receive(hub, lambda g: len(of_type(g, "LOCAL_POSITION_NED")) >= 26)
    times = [r.time_s for r in got if r.msg.get_type() == "LOCAL_POSITION_NED"]
    assert times[-1] - times[1] >= 24 * 0.02 * 0.9  # never faster than asked
    assert times[-1] - times[1] < 24 * 0.5  # much faster than the 2 Hz it started at
    assert ack_of(hub, 1, command(1, interval, position_id, -1)).result == 0
    after = receive(hub, lambda g: len(of_type(g, "HEARTBEAT")) >= 2)
    assert not of_type(after, "LOCAL_POSITION_NED")
    assert ack_of(hub, 1, command(1, interval, 0, 1e6)).result == dialect.MAV_RESULT_UNSUPPORTED
    too_fast = ack_of(hub, 1, command(1, interval, position_id, 10))
    assert too_fast.result == dialect.MAV_RESULT_DENIED


def test_arm_disarm_and_mode_are_acknowledged_and_shown_in_the_heartbeat(spawn, hub):
    start(spawn, hub)
    wait_found(hub)
    arm(hub)
    armed = dialect.MAV_MODE_FLAG_SAFETY_ARMED
    receive(hub, lambda g: any(m.base_mode & armed for m in of_type(g, "HEARTBEAT")))
    mode = ack_of(hub, 1, command(1, dialect.MAV_CMD_DO_SET_MODE, 1, 4))
    assert mode.result == dialect.MAV_RESULT_ACCEPTED
    receive(hub, lambda g: any(m.custom_mode == 4 for m in of_type(g, "HEARTBEAT")))
    disarm = ack_of(hub, 1, command(1, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 0.0))
    assert disarm.result == dialect.MAV_RESULT_ACCEPTED
    receive(hub, lambda g: any(not m.base_mode & armed for m in of_type(g, "HEARTBEAT")))
    for bad in (command(1, 400, math.nan), command(1, 400, 2.0), command(1, 176, 1, math.inf)):
        hub.send(bad, sysid=1)
        got = receive(hub, lambda g: of_type(g, "COMMAND_ACK") and of_type(g, "STATUSTEXT"))
        assert of_type(got, "COMMAND_ACK")[0].result == dialect.MAV_RESULT_DENIED
        assert "refused" in of_type(got, "STATUSTEXT")[0].text


def test_setpoints_with_either_standard_mask_move_it_there(spawn, hub):
    vehicle = start(spawn, hub, 1, "--slot-rate=50")
    wait_found(hub)
    arm(hub)
    setpoint = position_target(1, 40.0, 60.0)
    assert setpoint.type_mask == 3576
    hub.send(setpoint, sysid=1)
    echo = of_type(
        receive(hub, lambda g: of_type(g, "POSITION_TARGET_LOCAL_NED")), "POSITION_TARGET_LOCAL_NED"
    )
    assert (echo[0].x, echo[0].y, echo[0].type_mask) == (40.0, 60.0, 3576)
    ring = 300 / 128
    position_near(hub, 40.0, 60.0, 2 * ring, lambda: hub.send(setpoint, sysid=1))
    with_yaw = position_target(1, -30.0, 5.0, yaw=0.5)
    assert with_yaw.type_mask == 2552
    position_near(hub, -30.0, 5.0, 2 * ring, lambda: hub.send(with_yaw, sysid=1))
    assert vehicle.report()["refused"] == {}


def test_nan_and_out_of_arena_setpoints_are_refused_with_statustext(spawn, hub):
    vehicle = start(spawn, hub, 1, "--slot-rate=50", "--arena-min=-50,-50", "--arena-max=50,50")
    wait_found(hub)
    arm(hub)
    velocity = position_target(1, 5.0, 5.0)
    velocity.type_mask = 3527
    body = position_target(1, 5.0, 5.0)
    body.coordinate_frame = dialect.MAV_FRAME_BODY_NED
    bad = [position_target(1, math.nan, 0.0), position_target(1, 60.0, 0.0), velocity, body]
    texts = []
    for setpoint in bad:
        hub.send(setpoint, sysid=1)
        texts += of_type(receive(hub, lambda g: of_type(g, "STATUSTEXT")), "STATUSTEXT")
    assert [t.text.split(":")[0] for t in texts] == ["setpoint refused"] * 4
    assert "outside the arena" in texts[1].text
    got = receive(hub, lambda g: len(of_type(g, "FORMATION_STATE")) >= 5)
    assert not of_type(got, "POSITION_TARGET_LOCAL_NED")
    assert {(m.next_x, m.next_y) for m in of_type(got, "FORMATION_STATE")} == {START}
    report = vehicle.report()
    assert report["refused"] == {"setpoint": 4}
    assert report["position"] == list(START)


def test_a_follower_keeps_its_offset_to_the_relayed_reference(spawn, hub):
    leader = spawn(*vehicle_args(1, hub.port, "--start=0,0", "--slot-rate=30"))
    follower = spawn(*vehicle_args(2, hub.port, "--start=60,-40", "--slot-rate=30"))
    receive(hub, lambda g: {1, 2} <= set(hub.peers))
    arm(hub, 1)
    arm(hub, 2)
    goal = position_target(1, 30.0, 30.0)
    follow = dialect.MAVLink_formation_follow_message(2, 1, 1, 1, -20.0, 0.0)
    hub.send(dialect.MAVLink_formation_follow_message(2, 1, 1, 2, 0.0, 0.0), sysid=2)
    refusal = of_type(receive(hub, lambda g: of_type(g, "STATUSTEXT")), "STATUSTEXT")
    assert "reference 2" in refusal[0].text
    hub.send(goal, sysid=1)
    hub.send(follow, sysid=2)
    where: dict[int, tuple[float, float]] = {}
    relayed = [0]

    def relay_until_formed(got) -> bool:
        hub.send(goal, sysid=1)
        fresh, relayed[0] = got[relayed[0] :], len(got)
        for r in fresh:
            if r.msg.get_type() == "FORMATION_STATE":
                if r.msg.get_srcSystem() == 1:
                    hub.forward(r.msg, sysids=[2])
                where[r.msg.get_srcSystem()] = (r.msg.next_x, r.msg.next_y)
        if len(where) < 2:
            return False
        (lx, ly), (fx, fy) = where[1], where[2]
        return math.hypot(lx - 30, ly - 30) < 5 and math.hypot(fx - lx + 20, fy - ly) < 5

    got = receive(hub, relay_until_formed)
    states = [m for m in of_type(got, "FORMATION_STATE") if m.get_srcSystem() == 2]
    assert states[-1].phase == 1
    assert not states[-1].flags & dialect.FORMATION_STATE_FLAGS_REFERENCE_STALE
    stale = dialect.MAVLink_formation_follow_message(2, 1, 0, 1, 50.0, 50.0)
    hub.send(stale, sysid=2)
    arm(hub, 2)  # answered after the stale order was handled
    assert follower.report()["refused"] == {"follow": 1, "stale phase": 1}
    assert leader.report()["refused"] == {}


def test_in_lockstep_it_decides_only_on_ticks_and_repeats_lost_answers(spawn, hub):
    start(spawn, hub, 1, "--lockstep")
    wait_found(hub)
    arm(hub)
    hub.send(position_target(1, 50.0, 20.0), sysid=1)
    got = receive(hub, lambda g: len(of_type(g, "HEARTBEAT")) >= 2)
    assert all(m.flags & PENDING for m in of_type(got, "FORMATION_STATE"))
    decided = []
    for slot in (0, 0, 1, 7):
        hub.send(dialect.MAVLink_formation_tick_message(slot, 0), sysid=1)
        decided += of_type(receive(hub, lambda g: of_type(g, "FORMATION_STATE")), "FORMATION_STATE")
    assert [m.slot for m in decided] == [0, 0, 1, 7]
    assert decided[0].to_dict() == decided[1].to_dict()
    assert not decided[0].flags & PENDING
    assert decided[0].next_x > START[0] and decided[0].y == START[1]
    assert (decided[2].x, decided[2].y) == (decided[0].next_x, decided[0].next_y)


def _garbage(sysid_of_stranger: int) -> list[bytes]:
    """Random bytes (no frame start among them), a truncated frame, a bad CRC, an unknown
    message id, MAVLink 1."""
    mav = dialect.MAVLink(None, srcSystem=sysid_of_stranger, srcComponent=1)
    good = dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    header = struct.pack("<BBBBBBBHB", 0xFD, 2, 0, 0, 0, sysid_of_stranger, 1, 0xF000, 0)
    unknown = header + b"\x01\x02\x00\x00"
    mavlink1 = dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav, force_mavlink1=True)
    noise = bytes(b for b in os.urandom(96) if b not in (0xFD, 0xFE))
    return [noise, good[:-4], bad_crc, unknown, mavlink1]


def test_bad_input_is_counted_and_strangers_refused_and_it_keeps_working(spawn, hub):
    vehicle = start(spawn, hub, 1, "--lockstep")
    wait_found(hub)
    address = hub.address_of(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.bind(("127.0.0.1", 0))
        for datagram in _garbage(200):
            raw.sendto(datagram, address)
    with Link(f"udpout:{address[0]}:{address[1]}", source_system=9, source_component=1) as other:
        other.send(dialect.MAVLink_formation_tick_message(0, 1))
        other.send(dialect.MAVLink_formation_follow_message(1, 1, 1, 0, 1.0, 1.0))
        other.send(dialect.MAVLink_formation_state_message(0, 0, 1, 1, math.nan, 1, 0))
    arm(hub)  # still answering
    report = vehicle.report()
    dropped = report["link"]["dropped"]
    assert dropped["malformed_bad_prefix"] >= 1
    assert dropped["malformed_bad_crc"] == 1 and dropped["malformed_truncated"] == 1
    assert dropped["unknown_msgid"] == 1 and dropped["malformed_mavlink1"] == 1
    assert report["refused"] == {
        "tick from a vehicle": 1,
        "order from a vehicle": 1,
        "state not finite": 1,
    }
    assert report["position"] == list(START)


def test_with_signing_it_answers_only_frames_signed_with_its_key(spawn):
    key = bytes.fromhex(KEY)
    with (
        Link("udpin:127.0.0.1:0", source_system=255, source_component=190, signing_key=key) as hub,
        Link("udpin:127.0.0.1:0", source_system=254, source_component=190) as unsigned,
        Link(
            "udpin:127.0.0.1:0", source_system=253, source_component=190, signing_key=b"\x22" * 32
        ) as wrong,
    ):
        vehicle = start(spawn, hub, 1, f"--signing-key={KEY}")
        got = wait_found(hub)
        assert all(r.msg.get_msgbuf()[2] & dialect.MAVLINK_IFLAG_SIGNED for r in got)
        address = hub.address_of(1)
        for peer in (unsigned, wrong):
            peer.send(command(1, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), addr=address)
        arm(hub)
        assert not unsigned.poll(0.0) and not wrong.poll(0.0)
        dropped = vehicle.report()["link"]["dropped"]
    assert dropped == {"unsigned": 1, "bad_signature": 1}
