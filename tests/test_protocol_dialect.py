"""The formation dialect: XML rules, generated module freshness, round trip of its messages."""

import xml.etree.ElementTree as ET
from pathlib import Path

import pymavlink
import pytest

from protocol import regenerate
from protocol.link import Link
from protocol.mavlink import (
    GCS_COMPID,
    GCS_SYSID,
    TYPE_MASK_POSITION_ONLY,
    TYPE_MASK_POSITION_YAW,
    VEHICLE_COMPID,
    dialect,
)
from protocol.messages import heartbeat, position_target

OUR_IDS = range(54000, 60000)
FORMATION_MESSAGES = {
    "FORMATION_FOLLOW": 54000,
    "FORMATION_TICK": 54001,
    "FORMATION_STATE": 54002,
    "FORMATION_CLOCK": 54003,
}


def _our_xml() -> ET.Element:
    return ET.parse(regenerate.DIALECT_XML).getroot()


def test_generated_module_matches_mavgen_output(tmp_path: Path) -> None:
    fresh = tmp_path / "formation.py"
    regenerate.generate(fresh)
    assert fresh.read_bytes() == regenerate.GENERATED.read_bytes(), (
        f"protocol/generated/formation.py is stale for pymavlink {pymavlink.__version__}: "
        "run `python -m protocol.regenerate` and commit the result"
    )


def test_dialect_includes_common_and_is_mavlink2() -> None:
    assert [i.text for i in _our_xml().iter("include")] == ["common.xml"]
    assert dialect.WIRE_PROTOCOL_VERSION == "2.0"
    assert dialect.MAVLINK_MSG_ID_HEARTBEAT == 0  # common messages are there too


def test_message_ids_are_in_our_range_and_unallocated_upstream() -> None:
    ids = {m.get("name"): int(m.get("id")) for m in _our_xml().iter("message")}
    assert ids == FORMATION_MESSAGES
    upstream = Path(pymavlink.__file__).parent / "dialects" / "v20"
    taken = {
        int(m.get("id"))
        for xml in upstream.glob("*.xml")
        if xml.name != "formation.xml"
        for m in ET.parse(xml).getroot().iter("message")
    }
    assert all(i in OUR_IDS and i not in taken for i in ids.values())
    for name, msgid in FORMATION_MESSAGES.items():
        assert dialect.mavlink_map[msgid].msgname == name


def test_every_message_field_and_enum_entry_is_described() -> None:
    root = _our_xml()
    for message in root.iter("message"):
        assert message.findtext("description", "").strip(), message.get("name")
        for f in message.iter("field"):
            assert (f.text or "").strip(), f"{message.get('name')}.{f.get('name')}"
    for enum in root.iter("enum"):
        assert enum.findtext("description", "").strip(), enum.get("name")
        for entry in enum.iter("entry"):
            assert entry.findtext("description", "").strip(), entry.get("name")


def test_state_flags_enum_is_a_bitmask() -> None:
    flags = dialect.enums["FORMATION_STATE_FLAGS"]
    assert flags.bitmask
    values = [v for v, e in flags.items() if not e.name.endswith("_ENUM_END")]
    assert all(v & (v - 1) == 0 for v in values)
    assert dialect.FORMATION_STATE_FLAGS_HAS_GOAL == 1
    assert dialect.FORMATION_STATE_FLAGS_SETTLED == 2


def test_type_masks_mean_what_spec_says() -> None:
    ignored_motion = sum(
        getattr(dialect, f"POSITION_TARGET_TYPEMASK_{n}_IGNORE")
        for n in ("VX", "VY", "VZ", "AX", "AY", "AZ", "YAW_RATE")
    )
    assert ignored_motion == TYPE_MASK_POSITION_YAW
    assert ignored_motion | dialect.POSITION_TARGET_TYPEMASK_YAW_IGNORE == TYPE_MASK_POSITION_ONLY
    assert position_target(3, 1.0, 2.0).type_mask == TYPE_MASK_POSITION_ONLY
    assert position_target(3, 1.0, 2.0, yaw=0.5).type_mask == TYPE_MASK_POSITION_YAW


@pytest.fixture
def pair():
    """A GCS hub and one vehicle client on an ephemeral loopback port."""
    with Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID) as gcs:
        address = f"udpout:127.0.0.1:{gcs.port}"
        with Link(address, source_system=7, source_component=VEHICLE_COMPID) as vehicle:
            yield gcs, vehicle


def _one(link: Link):
    received = link.poll(2.0)
    assert len(received) == 1
    return received[0].msg


@pytest.mark.parametrize(
    "msg",
    [
        dialect.MAVLink_formation_follow_message(
            target_system=7,
            target_component=1,
            phase=3,
            reference_system=4,
            offset_x=-12.5,
            offset_y=0.25,
        ),
        dialect.MAVLink_formation_follow_message(7, 0, 65535, 0, 1e6, -1e6),
        dialect.MAVLink_formation_tick_message(slot=4_000_000_000, phase=2),
        dialect.MAVLink_formation_clock_message(slot_rate=1.5),
        dialect.MAVLink_formation_state_message(
            slot=17,
            phase=3,
            x=1.5,
            y=-2.75,
            next_x=2.5,
            next_y=-2.5,
            flags=dialect.FORMATION_STATE_FLAGS_HAS_GOAL | dialect.FORMATION_STATE_FLAGS_SETTLED,
        ),
        heartbeat(dialect.MAV_TYPE_GCS),
        position_target(7, 10.0, -20.0, yaw=1.25),
    ],
    ids=lambda m: m.get_type(),
)
def test_round_trip_both_directions(pair, msg) -> None:
    gcs, vehicle = pair
    vehicle.send(msg)
    got = _one(gcs)
    assert got.get_type() == msg.get_type()
    assert got.to_dict() == msg.to_dict()
    assert got.get_srcSystem() == 7
    gcs.send(msg, to=7)
    back = _one(vehicle)
    assert back.to_dict() == msg.to_dict()
    assert back.get_srcSystem() == GCS_SYSID


def test_frames_on_the_wire_are_mavlink2(pair) -> None:
    gcs, vehicle = pair
    raw = vehicle.send(dialect.MAVLink_formation_tick_message(1, 1))
    assert raw[0] == 0xFD
    assert int.from_bytes(raw[7:10], "little") == 54001
    assert _one(gcs).slot == 1
