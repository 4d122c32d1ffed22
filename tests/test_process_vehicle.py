"""The vehicle process, driven by a ground-station Link in the test: what only a real process
on real loopback sockets shows (it announces itself and answers over UDP, its options reach it,
it flies in real time, lockstep ticks over the wire, bad datagrams, signing). Everything it
answers to each message is tested in-process in test_vehicle.py."""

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
    hub.send(msg, to=sysid)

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


def test_it_announces_itself_and_answers_over_udp_with_its_options(spawn, hub):
    options = ("--telemetry-rate=20", "--arena-min=-50,-50", "--arena-max=50,50")
    vehicle = start(spawn, hub, 7, *options)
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
    ack, version = ack_of(
        hub, 7, command(7, dialect.MAV_CMD_REQUEST_MESSAGE, 148), also="AUTOPILOT_VERSION"
    )
    assert ack.result == dialect.MAV_RESULT_ACCEPTED
    assert ack.target_system == GCS_SYSID and ack.target_component == GCS_COMPID
    assert ack.get_srcSystem() == 7 and version.uid == 7
    _, interval = ack_of(
        hub, 7, command(7, dialect.MAV_CMD_GET_MESSAGE_INTERVAL, 32), also="MESSAGE_INTERVAL"
    )
    assert interval.interval_us == 50_000  # --telemetry-rate=20
    hub.send(position_target(7, 60.0, 0.0), to=7)
    refusal = of_type(receive(hub, lambda g: of_type(g, "STATUSTEXT")), "STATUSTEXT")
    assert "outside the fence" in refusal[0].text  # --arena-max=50,50
    report = vehicle.report()
    assert report["position"] == list(START) and report["refused"] == {"setpoint": 1}


def test_a_setpoint_flies_it_there_in_real_time(spawn, hub):
    vehicle = start(spawn, hub, 1, "--slot-rate=50")
    wait_found(hub)
    arm(hub)
    setpoint = position_target(1, 40.0, 60.0)
    ring = 300 / 128
    position_near(hub, 40.0, 60.0, 2 * ring, lambda: hub.send(setpoint, to=1))
    assert vehicle.report()["refused"] == {}


def test_in_lockstep_it_decides_only_on_ticks_and_repeats_lost_answers(spawn, hub):
    start(spawn, hub, 1, "--lockstep")
    wait_found(hub)
    arm(hub)
    hub.send(position_target(1, 50.0, 20.0), to=1)
    # half a second of telemetry: three slots of the default 6 Hz, had it been real time
    got = receive(hub, lambda g: len(of_type(g, "LOCAL_POSITION_NED")) >= 5)
    assert all(m.flags & PENDING for m in of_type(got, "FORMATION_STATE"))
    decided = []
    for slot in (0, 0, 1, 7):
        hub.send(dialect.MAVLink_formation_tick_message(slot, 0), to=1)
        decided += of_type(receive(hub, lambda g: of_type(g, "FORMATION_STATE")), "FORMATION_STATE")
    assert [m.slot for m in decided] == [0, 0, 1, 7]
    assert decided[0].to_dict() == decided[1].to_dict()
    assert not decided[0].flags & PENDING
    assert decided[0].next_x > START[0] and decided[0].y == START[1]
    assert (decided[2].x, decided[2].y) == (decided[0].next_x, decided[0].next_y)


def _garbage(sysid_of_stranger: int) -> list[bytes]:
    """Random bytes (no frame start among them), a truncated frame, a bad CRC, an unknown
    message id."""
    mav = dialect.MAVLink(None, srcSystem=sysid_of_stranger, srcComponent=1)
    good = dialect.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    header = struct.pack("<BBBBBBBHB", 0xFD, 2, 0, 0, 0, sysid_of_stranger, 1, 0xF000, 0)
    unknown = header + b"\x01\x02\x00\x00"
    noise = bytes(b for b in os.urandom(96) if b not in (0xFD, 0xFE))
    return [noise, good[:-4], bad_crc, unknown]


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
    assert dropped["unknown_msgid"] == 1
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
            peer.send(command(1, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), to=address)
        arm(hub)
        assert not unsigned.poll(0.0) and not wrong.poll(0.0)
        dropped = vehicle.report()["link"]["dropped"]
    assert dropped == {"unsigned": 1, "bad_signature": 1}


def after_landing(got) -> list:
    """What came after the vehicle said it landed."""
    kinds = [(r.msg.get_type(), getattr(r.msg, "text", None)) for r in got]
    if ("STATUSTEXT", "failsafe: landed") not in kinds:
        return []
    return [r.msg for r in got[kinds.index(("STATUSTEXT", "failsafe: landed")) + 1 :]]


def test_a_vehicle_whose_gcs_falls_silent_holds_then_lands(spawn, hub):
    gcs_timeout_s, land_after_s, slot_s = 1.0, 1.5, 0.1
    vehicle = start(
        spawn,
        hub,
        1,
        f"--slot-rate={1 / slot_s}",
        "--telemetry-rate=20",
        f"--gcs-timeout={gcs_timeout_s}",
        f"--land-after={land_after_s}",
        "--setpoint-timeout=30",  # the stream's own timeout out of the way
    )
    wait_found(hub)
    arm(hub)
    hub.send(position_target(1, 600.0, 20.0), to=1)  # far: 12 s of flight
    # The last frame it hears from a GCS; its echo tells when, on the vehicle's clock.
    got = receive(hub, lambda g: of_type(g, "POSITION_TARGET_LOCAL_NED"))
    silent_ms = of_type(got, "POSITION_TARGET_LOCAL_NED")[0].time_boot_ms
    wanted = ("EXTENDED_SYS_STATE", "HEARTBEAT", "LOCAL_POSITION_NED")
    got += receive(hub, lambda g: {m.get_type() for m in after_landing(got + g)} >= set(wanted))
    texts = [m.text for m in of_type(got, "STATUSTEXT")]
    assert texts == ["failsafe: no GCS for 1.0 s, holding", "failsafe: landed"]
    positions = of_type(got, "LOCAL_POSITION_NED")
    window = (silent_ms + 2000 * slot_s, silent_ms + 1000 * (gcs_timeout_s - slot_s))
    flying = [p for p in positions if window[0] < p.time_boot_ms < window[1]]
    assert flying and all(p.vx > 0 for p in flying)
    held_from_ms = silent_ms + 1000 * (gcs_timeout_s + slot_s)
    [held] = {(p.x, p.y) for p in positions if p.time_boot_ms > held_from_ms}
    assert held[0] < 600.0 - 500.0
    after = {m.get_type(): m for m in reversed(after_landing(got))}  # the first of each type
    assert after["EXTENDED_SYS_STATE"].landed_state == dialect.MAV_LANDED_STATE_ON_GROUND
    assert not after["HEARTBEAT"].base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED
    landed_ms = after["LOCAL_POSITION_NED"].time_boot_ms
    assert landed_ms >= silent_ms + 1000 * (gcs_timeout_s + land_after_s)
    report = vehicle.report()
    assert report["armed"] is False and tuple(report["position"]) == pytest.approx(held)
