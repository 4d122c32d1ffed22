"""The station's fence sent to a stock autopilot by the mission protocol, against the plain
autopilot's side of it, as each real one was measured to take it."""

from __future__ import annotations

import math
import struct

import pytest

from gcs.station.pilots.ardupilot import ArduPilot
from gcs.station.pilots.fence_upload import FenceUpload, Param, fence_items
from gcs.station.pilots.px4 import Px4
from protocol.geodetic import DEFAULT_ORIGIN
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect
from vehicle_sim.autopilot import PlainConfig, PlainVehicle
from vehicle_sim.fence import Fence
from vehicle_sim.firmware import ARDUPILOT, PX4

FENCE = Fence(((-200.0, -150.0), (220.0, -150.0), (220.0, 180.0), (-200.0, 180.0)), 40.0)


def wired(msg, sysid: int, compid: int):
    """msg as it arrives from (sysid, compid): packed and parsed."""
    encoder = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return encoder.parse_char(msg.pack(encoder))


def upload(pilot, firmware) -> tuple[FenceUpload, PlainVehicle, list[str]]:
    """The fence sent until done (or 50 exchanges), the vehicle answering; what went to it."""
    vehicle = PlainVehicle(PlainConfig(sysid=3, start=(0.0, 0.0), firmware=firmware), 0.0)
    sending = FenceUpload(3, fence_items(FENCE, DEFAULT_ORIGIN, 3), pilot.fence_params(FENCE))
    sent, now = [], 0.0
    for _ in range(50):
        if sending.done:
            break
        outgoing = sending.due(now)
        while outgoing is not None:
            sent.append(outgoing.get_type())
            replies = vehicle.receive(wired(outgoing, GCS_SYSID, GCS_COMPID), now)
            outgoing = None
            for reply in replies:
                answer = sending.heard(wired(reply, 3, 1), now)
                outgoing = answer or outgoing
        now += 1.0
    return sending, vehicle, sent


@pytest.mark.parametrize(
    ("pilot", "firmware", "requests"),
    [(ArduPilot, ARDUPILOT, "MISSION_REQUEST"), (Px4, PX4, "MISSION_REQUEST_INT")],
)
def test_the_fence_is_uploaded_and_enabled_the_way_each_autopilot_takes_it(
    pilot, firmware, requests
):
    sending, vehicle, sent = upload(pilot, firmware)
    assert sending.done and sending.failure is None
    assert sent.count("MISSION_COUNT") == 1 and sent.count("MISSION_ITEM_INT") == 4
    uploaded = vehicle.fence_mission.fence
    for corner, got in zip(FENCE.vertices, uploaded.vertices, strict=True):
        assert math.dist(corner, got) < 0.02  # 1e-7 degrees are 1.1 cm
    for param in pilot.fence_params(FENCE):
        assert vehicle.fence_mission.value(param.name) == param.value


def test_px4_ignores_an_integer_sent_as_a_float_and_the_upload_waits_for_it():
    vehicle = PlainVehicle(PlainConfig(sysid=3, start=(0.0, 0.0), firmware=PX4), 0.0)
    as_float = dialect.MAVLink_param_set_message(
        3, 1, b"GF_ACTION", 3.0, dialect.MAV_PARAM_TYPE_REAL32
    )
    assert vehicle.receive(wired(as_float, GCS_SYSID, GCS_COMPID), 0.0) == []
    (value,) = vehicle.receive(
        wired(Param("GF_ACTION", 3.0, True).message(3), GCS_SYSID, GCS_COMPID), 0.0
    )
    assert value.param_type == dialect.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 3


def test_a_fence_refused_is_the_vehicles_failure_with_the_reason():
    sending = FenceUpload(3, fence_items(FENCE, DEFAULT_ORIGIN, 3), [])
    sending.due(0.0)
    refusal = dialect.MAVLink_mission_ack_message(
        GCS_SYSID, GCS_COMPID, dialect.MAV_MISSION_NO_SPACE, dialect.MAV_MISSION_TYPE_FENCE
    )
    assert sending.heard(wired(refusal, 3, 1), 0.1) is None
    assert sending.failure == "fence refused: MAV_MISSION_NO_SPACE" and not sending.done


def test_an_unanswered_step_is_sent_again_every_second_but_not_while_items_are_asked_for():
    sending = FenceUpload(3, fence_items(FENCE, DEFAULT_ORIGIN, 3), [])
    assert sending.due(0.0).get_type() == "MISSION_COUNT"
    assert sending.due(0.5) is None and sending.due(1.0).get_type() == "MISSION_COUNT"
    asked = dialect.MAVLink_mission_request_message(
        GCS_SYSID, GCS_COMPID, 0, dialect.MAV_MISSION_TYPE_FENCE
    )
    assert sending.heard(wired(asked, 3, 1), 1.8).seq == 0
    assert sending.due(2.0) is None  # (measured: ArduCopter, busy at boot, asked 1.2 s late)
    disturbed = dialect.MAVLink_mission_ack_message(
        GCS_SYSID, GCS_COMPID, dialect.MAV_MISSION_INVALID_SEQUENCE, dialect.MAV_MISSION_TYPE_FENCE
    )
    assert sending.heard(wired(disturbed, 3, 1), 2.1) is None and sending.failure is None
    assert sending.due(2.9).get_type() == "MISSION_COUNT"  # begun again
