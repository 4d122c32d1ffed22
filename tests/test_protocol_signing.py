"""MAVLink 2 signing on the link: what is accepted, what is refused and counted."""

import socket
import time
from collections.abc import Iterator

import pytest

from protocol.link import EVERYONE, Link, Received
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.signing import (
    SIGNING_EPOCH_UNIX_S,
    TIMESTAMP_UNITS_PER_S,
    key_from_hex,
    signing_timestamp,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


def tick(slot: int = 1) -> dialect.MAVLink_formation_tick_message:
    return dialect.MAVLink_formation_tick_message(slot=slot, phase=1)


def receive(link: Link, timeout: float = 0.5) -> list[Received]:
    """Everything accepted until the link has been quiet for a moment (or timeout passes)."""
    got: list[Received] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        batch = link.poll(0.05)
        if not batch and (got or link.stats.rx_dropped):
            break
        got += batch
    return got


def timestamp_of(frame: bytes) -> int:
    return int.from_bytes(frame[-12:-6], "little")


@pytest.fixture
def hub() -> Iterator[Link]:
    with Link(
        "udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID, signing_key=KEY
    ) as link:
        yield link


def vehicle(hub: Link, key: bytes | None, **kwargs) -> Link:
    return Link(
        f"udpout:127.0.0.1:{hub.port}",
        source_system=kwargs.pop("sysid", 1),
        source_component=VEHICLE_COMPID,
        signing_key=key,
        **kwargs,
    )


def test_signed_frames_are_accepted_both_ways(hub: Link) -> None:
    with vehicle(hub, KEY) as v:
        frame = v.send(tick(3))
        assert frame[2] & dialect.MAVLINK_IFLAG_SIGNED and len(frame) == 10 + frame[1] + 2 + 13
        (got,) = receive(hub)
        assert got.msg.slot == 3 and got.msg._signed
        hub.send(tick(4), to=1)
        assert [r.msg.slot for r in receive(v)] == [4]
    assert hub.stats.rx_dropped == 0


def test_unsigned_frames_are_refused(hub: Link) -> None:
    with vehicle(hub, None) as v:
        v.send(tick())
        assert receive(hub) == []
    assert hub.stats.unsigned == 1
    assert hub.peers == {}


def test_mavlink1_frames_are_refused_by_a_signing_link(hub: Link) -> None:
    """A MAVLink 1 frame cannot carry a signature."""
    mav = dialect.MAVLink(None, srcSystem=1, srcComponent=VEHICLE_COMPID)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        beat = dialect.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
        raw.sendto(beat.pack(mav, force_mavlink1=True), ("127.0.0.1", hub.port))
        assert receive(hub) == []
    assert hub.stats.unsigned == 1
    assert hub.peers == {}


def test_frames_signed_with_another_key_are_refused(hub: Link) -> None:
    with vehicle(hub, OTHER_KEY) as v:
        v.send(tick())
        assert receive(hub) == []
    assert hub.stats.bad_signature == 1
    assert hub.peers == {}


def test_a_replayed_frame_is_refused(hub: Link) -> None:
    with vehicle(hub, KEY) as v:
        frame = v.send(tick(1))
        assert len(receive(hub)) == 1
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        attacker.sendto(frame, ("127.0.0.1", hub.port))
        attacker.close()
        assert receive(hub) == []
        assert hub.stats.replayed == 1
        v.send(tick(2))
        assert [r.msg.slot for r in receive(hub)] == [2]


def test_a_forged_future_timestamp_does_not_block_the_genuine_stream(hub: Link) -> None:
    forger = dialect.MAVLink(None, srcSystem=1, srcComponent=VEHICLE_COMPID)
    forger.signing.secret_key = OTHER_KEY
    forger.signing.sign_outgoing = True
    forger.signing.timestamp = 2**47
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.sendto(tick(666).pack(forger), ("127.0.0.1", hub.port))
    attacker.close()
    assert receive(hub) == []
    assert hub.stats.bad_signature == 1
    with vehicle(hub, KEY) as v:
        v.send(tick(1))
        assert [r.msg.slot for r in receive(hub)] == [1]


def test_outgoing_timestamps_strictly_increase_and_follow_the_clock(hub: Link) -> None:
    now = [time.time()]
    frames: list[bytes] = []
    with vehicle(hub, KEY, clock=lambda: now[0]) as v:
        v.on_frame = lambda direction, t, peer, raw, msg: frames.append(raw)
        for slot in range(50):
            v.send(tick(slot))
        now[0] += 10.0
        v.send(tick(50), to=EVERYONE)
    stamps = [timestamp_of(f) for f in frames]
    assert all(a < b for a, b in zip(stamps, stamps[1:], strict=False))
    assert stamps[-1] >= signing_timestamp(now[0])
    assert len(receive(hub)) == 51


def test_a_peer_whose_link_opened_long_ago_is_accepted(hub: Link) -> None:
    now = [time.time() - 600.0]
    with vehicle(hub, KEY, clock=lambda: now[0]) as v:
        now[0] += 600.0  # ten idle minutes later its first frame is stamped with the time now
        v.send(tick(1))
        assert [r.msg.slot for r in receive(hub)] == [1]


def test_a_new_stream_far_behind_our_clock_is_refused(hub: Link) -> None:
    with vehicle(hub, KEY, clock=lambda: time.time() - 600.0) as v:
        v.send(tick(1))
        assert receive(hub) == []
    assert hub.stats.replayed == 1


def test_key_from_hex() -> None:
    assert key_from_hex(KEY.hex()) == KEY
    assert key_from_hex(f"  {KEY.hex().upper()}\n") == KEY
    with pytest.raises(ValueError, match="32 bytes"):
        key_from_hex("abcd")
    with pytest.raises(ValueError, match="hexadecimal"):
        key_from_hex("zz" * 32)


def test_signing_timestamp_units() -> None:
    assert signing_timestamp(SIGNING_EPOCH_UNIX_S + 1.0) == TIMESTAMP_UNITS_PER_S == 100_000
    assert signing_timestamp(0.0) == 0
