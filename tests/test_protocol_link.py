"""The UDP link on real loopback sockets: hub addressing, relaying, bad input, frame hook."""

import random
import socket
import struct
import time
from collections.abc import Callable, Iterator

import pytest

from protocol.errors import LinkError, UnknownSystemError
from protocol.link import BATCH_BYTES, EVERYONE, Everyone, Link, Received
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import heartbeat


def tick(slot: int = 1) -> dialect.MAVLink_formation_tick_message:
    return dialect.MAVLink_formation_tick_message(slot=slot, phase=1)


def state(slot: int = 1) -> dialect.MAVLink_formation_state_message:
    return dialect.MAVLink_formation_state_message(slot, 1, 1.0, 2.0, 1.5, 2.5, 0)


def receive(link: Link, count: int, timeout: float = 2.0) -> list[Received]:
    """Poll until count frames are accepted or timeout passes."""
    got: list[Received] = []
    deadline = time.monotonic() + timeout
    while len(got) < count and time.monotonic() < deadline:
        got += link.poll(0.05)
    return got


def settle(link: Link, done: Callable[[], bool], timeout: float = 2.0) -> list[Received]:
    """Poll until done() holds (or timeout passes); returns what was accepted meanwhile."""
    got: list[Received] = []
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        got += link.poll(0.05)
    return got


def pack(msg, sysid: int = 9, *, mavlink1: bool = False) -> bytes:
    """Frame bytes for msg as sysid would send them."""
    return msg.pack(dialect.MAVLink(None, srcSystem=sysid, srcComponent=1), force_mavlink1=mavlink1)


def frame_with_id(msgid: int, payload: bytes = b"\x01\x02") -> bytes:
    """A MAVLink 2 frame of any message id (CRC not meaningful for ids the dialect lacks)."""
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 9, 1, msgid & 0xFFFF, msgid >> 16
    )
    return header + payload + b"\x00\x00"


@pytest.fixture
def raw(hub: Link) -> Iterator[Callable[[bytes], None]]:
    """Send raw datagrams to the hub from a plain socket."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    yield lambda data: sock.sendto(data, ("127.0.0.1", hub.port))
    sock.close()


def vehicle(hub: Link, sysid: int) -> Link:
    return Link(
        f"udpout:127.0.0.1:{hub.port}", source_system=sysid, source_component=VEHICLE_COMPID
    )


def test_hub_keeps_one_address_per_sysid_and_sends_to_the_right_one(hub: Link) -> None:
    vehicles = {sysid: vehicle(hub, sysid) for sysid in (1, 2, 3)}
    try:
        for v in vehicles.values():
            v.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        assert len(receive(hub, 3)) == 3
        assert {s: p.address for s, p in hub.peers.items()} == {
            s: v.local_address for s, v in vehicles.items()
        }
        hub.send(tick(5), to=2)
        assert [r.msg.slot for r in receive(vehicles[2], 1)] == [5]
        assert vehicles[1].poll(0.1) == [] and vehicles[3].poll(0.0) == []
    finally:
        for v in vehicles.values():
            v.close()


def test_reply_to_the_address_a_frame_came_from(hub: Link) -> None:
    with vehicle(hub, 4) as v:
        v.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        (got,) = receive(hub, 1)
        hub.send(tick(9), to=got.peer)
        assert [r.msg.slot for r in receive(v, 1)] == [9]


def test_broadcast_reaches_every_known_system_but_the_excluded(hub: Link) -> None:
    vehicles = [vehicle(hub, sysid) for sysid in (1, 2, 3)]
    try:
        for v in vehicles:
            v.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        receive(hub, 3)
        hub.send(tick(2), to=Everyone(exclude={3}))
        assert [len(receive(v, 1, timeout=0.3)) for v in vehicles] == [1, 1, 0]
        assert hub.stats.tx["FORMATION_TICK"] == 2
    finally:
        for v in vehicles:
            v.close()


def test_forward_relays_exact_bytes_keeping_the_source(hub: Link) -> None:
    vehicles = {sysid: vehicle(hub, sysid) for sysid in (1, 2, 3)}
    try:
        for v in vehicles.values():
            v.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        receive(hub, 3)
        sent = vehicles[1].send(state(7))
        (got,) = receive(hub, 1)
        assert hub.forward(got.msg) == 2
        for sysid in (2, 3):
            (relayed,) = receive(vehicles[sysid], 1)
            assert relayed.msg.get_srcSystem() == 1
            assert bytes(relayed.msg.get_msgbuf()) == sent
        assert vehicles[1].poll(0.1) == []
        assert hub.forward(got.msg, to=[2]) == 1
        assert len(receive(vehicles[2], 1)) == 1
    finally:
        for v in vehicles.values():
            v.close()


def test_a_restarted_vehicle_is_reached_at_its_new_address(hub: Link) -> None:
    with vehicle(hub, 5) as old:
        old.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        receive(hub, 1)
    with vehicle(hub, 5) as new:
        new.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        receive(hub, 1)
        assert hub.address_of(5) == new.local_address
        assert hub.stats.address_changes == 1
        hub.send(tick(), to=5)
        assert len(receive(new, 1)) == 1


def test_hub_needs_a_destination(hub: Link) -> None:
    with pytest.raises(UnknownSystemError, match="system 8"):
        hub.send(tick(), to=8)
    with pytest.raises(LinkError, match="listens"):
        hub.send(tick())


def test_several_frames_in_one_datagram(hub: Link, raw) -> None:
    raw(pack(tick(1)) + pack(tick(2)) + pack(state()))
    assert [r.msg.get_type() for r in receive(hub, 3)] == [
        "FORMATION_TICK",
        "FORMATION_TICK",
        "FORMATION_STATE",
    ]


def test_bad_crc_is_counted_and_dropped(hub: Link, raw) -> None:
    frame = bytearray(pack(tick()))
    frame[-1] ^= 0xFF
    raw(bytes(frame))
    raw(pack(tick(2)))
    assert [r.msg.slot for r in receive(hub, 1)] == [2]
    assert hub.stats.malformed == {"bad_crc": 1}
    assert 9 in hub.peers  # learned from the good frame only
    assert hub.stats.rx == {"FORMATION_TICK": 1}


def test_truncated_frame_never_joins_the_next_datagram(hub: Link, raw) -> None:
    raw(pack(state())[:-3])
    raw(pack(tick(3)))
    assert [r.msg.slot for r in receive(hub, 1)] == [3]
    assert hub.stats.malformed == {"truncated": 1}


def test_junk_before_a_frame_is_skipped(hub: Link, raw) -> None:
    raw(b"\x00\x11\x22" + pack(tick(4)))
    assert [r.msg.slot for r in receive(hub, 1)] == [4]
    assert hub.stats.malformed == {"bad_prefix": 1}


def test_unknown_message_id_is_counted_by_id(hub: Link, raw) -> None:
    raw(frame_with_id(59999))
    raw(frame_with_id(59999) + pack(tick(6)))
    assert [r.msg.slot for r in receive(hub, 1)] == [6]
    assert hub.stats.unknown_msgid == {59999: 2}


def test_mavlink1_frames_are_accepted_as_frames(hub: Link, raw) -> None:
    """ArduPilot's first frames may be MAVLink 1: they are frames like any other."""
    raw(pack(heartbeat(dialect.MAV_TYPE_QUADROTOR), mavlink1=True) + pack(tick(6)))
    got = receive(hub, 2)
    assert [r.msg.get_type() for r in got] == ["HEARTBEAT", "FORMATION_TICK"]
    assert got[0].msg.get_srcSystem() == 9 and got[0].msg.type == dialect.MAV_TYPE_QUADROTOR
    assert hub.stats.rx_dropped == 0 and 9 in hub.peers


def test_random_bytes_never_raise_and_every_byte_reaches_the_hook(hub: Link, raw) -> None:
    seen: list[bytes] = []
    hub.on_frame = lambda direction, t, peer, data, msg: seen.append(data)
    rng = random.Random(20240601)
    sent: list[bytes] = []
    for _ in range(300):
        blob = bytearray(rng.randbytes(rng.randrange(0, 300)))
        if blob and rng.random() < 0.5:
            blob[0] = rng.choice((0xFD, 0xFE))  # look like a frame start
        sent.append(bytes(blob))
    sent.append(pack(tick(77)))
    for datagram in sent:
        raw(datagram)
    got = settle(hub, lambda: hub.stats.rx_datagrams == len(sent))
    assert [r.msg.slot for r in got] == [77]
    assert hub.stats.rx_dropped > 100
    assert b"".join(seen) == b"".join(sent)


def test_whitelist_drops_unknown_systems() -> None:
    with (
        Link(
            "udpin:127.0.0.1:0",
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            allowed_systems={1},
        ) as hub,
        vehicle(hub, 1) as friend,
        vehicle(hub, 2) as stranger,
    ):
        stranger.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        friend.send(heartbeat(dialect.MAV_TYPE_GROUND_ROVER))
        assert [r.msg.get_srcSystem() for r in receive(hub, 1)] == [1]
        settle(hub, lambda: hub.stats.unknown_system[2] == 1)
        assert hub.stats.unknown_system == {2: 1}
        assert set(hub.peers) == {1}


def test_frame_hook_sees_exact_bytes_both_ways(hub: Link, raw) -> None:
    hub_frames: list[tuple] = []
    hub.on_frame = lambda *frame: hub_frames.append(frame)
    with vehicle(hub, 1) as v:
        v_frames: list[tuple] = []
        v.on_frame = lambda *frame: v_frames.append(frame)
        sent = v.send(state(3))
        bad = b"\xfd\x01\x00"
        raw(bad)
        receive(hub, 1)
        settle(hub, lambda: len(hub_frames) == 2)
        reply = hub.send(tick(4), to=1)
        receive(v, 1)
    hub_port = ("127.0.0.1", hub.port)
    assert [(d, p, b) for d, _, p, b, _ in v_frames] == [
        ("tx", hub_port, sent),
        ("rx", hub_port, reply),
    ]
    directions = [(d, b, m is None) for d, _, _, b, m in hub_frames]
    assert ("rx", sent, False) in directions
    assert ("rx", bad, True) in directions
    assert directions[-1] == ("tx", reply, False)
    assert all(isinstance(t, float) for _, t, _, _, _ in hub_frames)


def test_sequence_numbers_advance(hub: Link) -> None:
    with vehicle(hub, 1) as v:
        seqs = [v.send(tick(i))[4] for i in range(300)]
    assert seqs[:3] == [0, 1, 2]
    assert seqs[256] == 0


@pytest.fixture(name="raw_peer")
def raw_peer_fixture(hub: Link) -> Iterator[socket.socket]:
    """A plain UDP socket the hub knows as system 4: it sees the hub's datagrams as they are."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(2.0)
        sock.sendto(pack(heartbeat(dialect.MAV_TYPE_QUADROTOR), 4), ("127.0.0.1", hub.port))
        settle(hub, lambda: 4 in hub.peers)
        yield sock


def frames_of(datagram: bytes) -> list:
    return dialect.MAVLink(None).parse_buffer(datagram) or []


def test_relays_held_back_leave_in_one_datagram_per_receiver_before_anything_else(hub, raw_peer):
    relayed = [dialect.MAVLink(None).decode(bytearray(pack(state(k), 7))) for k in (1, 2, 3)]
    for msg in relayed:
        assert hub.forward(msg, to=[4], hold=True) == 1
    hub.send(tick(9), to=4)  # held relays go first
    first, second = raw_peer.recv(65535), raw_peer.recv(65535)
    assert [m.slot for m in frames_of(first)] == [1, 2, 3]
    assert [m.get_type() for m in frames_of(second)] == ["FORMATION_TICK"]
    assert hub.stats.tx["FORMATION_STATE"] == 3 and hub.stats.tx_datagrams == 2


def test_many_held_relays_are_cut_into_datagrams_under_an_ethernet_mtu(hub, raw_peer):
    msg = dialect.MAVLink(None).decode(bytearray(pack(state(), 7)))
    for _ in range(100):
        hub.forward(msg, to=[4], hold=True)
    hub.flush()
    sizes, count = [], 0
    while count < 100:
        datagram = raw_peer.recv(65535)
        sizes.append(len(datagram))
        count += len(frames_of(datagram))
    assert count == 100 and len(sizes) > 1 and max(sizes) <= BATCH_BYTES


def test_messages_sent_together_share_a_datagram_and_are_each_counted(hub, raw_peer):
    hub.send_batch([tick(1), tick(2), heartbeat(dialect.MAV_TYPE_GCS)], to=EVERYONE)
    datagram = raw_peer.recv(65535)
    assert [m.get_type() for m in frames_of(datagram)] == [
        "FORMATION_TICK",
        "FORMATION_TICK",
        "HEARTBEAT",
    ]
    assert hub.stats.tx_datagrams == 1 and hub.stats.tx.total() == 3
