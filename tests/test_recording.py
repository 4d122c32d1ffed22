"""The recorder on real loopback links, read back with the mcap package's reader and ours. A
Recorder starts its writer process: the tests that record are marked `process`."""

import hashlib
import json
import signal
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from gcs.recording import foxglove, schemas
from gcs.recording.decoded import Decoder
from gcs.recording.metadata import fence_of, origin_of
from gcs.recording.reader import read_recording
from gcs.recording.recorder import Recorder, finish_on_signals, log_path
from gcs.recording.wire import RAW_TOPIC, SCENE_TOPIC, parse_entries
from protocol.errors import FormationError
from protocol.geodetic import DEFAULT_ORIGIN, Origin, to_local
from protocol.link import EVERYONE, Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import heartbeat
from vehicle_sim.fence import Fence

SYSIDS = (1, 2, 3)
SLOTS = 6
ORIGIN = Origin(-33.9, 18.4, 12.0)
GARBAGE = b"\xfd\x05not a frame at all"
SCENE_ENTITY_FIELDS = {
    "timestamp",
    "frame_id",
    "id",
    "lifetime",
    "frame_locked",
    "metadata",
    "arrows",
    "cubes",
    "spheres",
    "cylinders",
    "lines",
    "triangles",
    "texts",
    "models",
}
"""foxglove.SceneEntity's fields (github.com/foxglove/schemas, SceneEntity)."""


@dataclass
class Run:
    path: Path
    seen: list[tuple]
    """Every on_frame call: (direction, time_s, peer, raw, dropped)."""
    states_sent: dict[int, int]


def poll_until(link: Link, done, timeout: float = 3.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout
    while not done(got) and time.monotonic() < deadline:
        got += link.poll(0.05)
    return got


def fly(path: Path) -> Run:
    """A hub and three vehicles: states relayed, ticks broadcast, goals sent, one bad datagram."""
    recorder = Recorder(
        path,
        command_line=["formation", "fly", "--seed", "5"],
        parameters={"vehicles": 3, "radius": 2.5},
        seed=5,
        link="udpin:hub",
        origin=ORIGIN,
    )
    seen: list[tuple] = []

    def hook(direction, time_s, peer, raw, msg) -> None:
        seen.append((direction, time_s, peer, raw, msg is None))
        recorder.frame(direction, time_s, peer, raw, msg)

    hub = Link(
        "udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID, on_frame=hook
    )
    vehicles = {
        s: Link(f"udpout:127.0.0.1:{hub.port}", source_system=s, source_component=VEHICLE_COMPID)
        for s in SYSIDS
    }
    garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for v in vehicles.values():
            v.send(heartbeat(dialect.MAV_TYPE_QUADROTOR))
        poll_until(hub, lambda got: len(got) >= len(SYSIDS))
        recorder.event(time.time(), "phase_started", {"name": "form", "phase": 1})
        for s in SYSIDS:
            hub.send(dialect.MAVLink_formation_follow_message(s, 1, 1, 0, s, -s), to=s)
        garbage.sendto(GARBAGE, ("127.0.0.1", hub.port))
        for k in range(SLOTS):
            for s, v in vehicles.items():
                v.send(dialect.MAVLink_formation_state_message(k, 1, s, k, s, k + 1, 1))
            for r in poll_until(hub, lambda got: len(got) >= len(SYSIDS)):
                hub.forward(r.msg)
            hub.send(dialect.MAVLink_formation_tick_message(k, 1), to=EVERYONE)
            positions = {s: (100.0 * s + 0.125, -40.0 * k) for s in SYSIDS}
            goals = {s: (float(s), -float(s)) for s in SYSIDS}
            altitudes = {s: 5.0 * s for s in SYSIDS}
            recorder.scene(
                time.time(), positions, goals, list(goals.values()), {2: 1, 3: 1}, altitudes
            )
        report = {"name": "form", "phase": 1, "practical_cost": 4.5, "min_separation": float("inf")}
        recorder.event(time.time(), "phase_finished", report)
        recorder.event(time.time(), "vehicle_lost", {"system": 3})
    finally:
        recorder.close()
        for link in (hub, *vehicles.values()):
            link.close()
        garbage.close()
    return Run(path, seen, {s: SLOTS for s in SYSIDS})


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Run:
    return fly(tmp_path_factory.mktemp("recording") / "run.mcap")


def messages(path: Path, topics=None) -> list:
    """(schema, channel, message) of every message, by the mcap package's own reader."""
    with open(path, "rb") as file:
        return list(make_reader(file).iter_messages(topics=topics, log_time_order=False))


@pytest.mark.process
def test_the_raw_channel_holds_every_frame_byte_for_byte(run: Run) -> None:
    raw = messages(run.path, [RAW_TOPIC])
    peers: dict = {}
    frames: list = []
    for _, _, message in raw:
        entries = parse_entries(message.data, peers)
        assert message.log_time == message.publish_time == entries[0].time_ns
        assert message.sequence == len(frames)  # the index of its first frame
        frames += entries
    assert [(f.time_ns, f.tx, f.dropped, f.peer, f.data) for f in frames] == [
        (int(time_s * 1e9), direction == "tx", dropped, peer, data)
        for direction, time_s, peer, data, dropped in run.seen
    ]
    schema, channel, _ = raw[0]
    assert channel.message_encoding == schema.name == schema.encoding == "mavlink.raw"
    assert channel.metadata == {"link": "udpin:hub", "dialect": "formation"}
    ours = read_recording(run.path)
    assert ours.finished and not ours.problems
    assert ours.frames == frames
    assert b"".join(f.data for f in ours.frames if f.dropped) == GARBAGE


@pytest.mark.process
def test_the_summary_section_indexes_every_channel(run: Run) -> None:
    with open(run.path, "rb") as file:
        summary = make_reader(file).get_summary()
    assert summary is not None and summary.chunk_indexes and summary.statistics
    counts = {
        channel.topic: summary.statistics.channel_message_counts[channel.id]
        for channel in summary.channels.values()
    }
    assert 0 < counts[RAW_TOPIC] < len(run.seen)  # several frames per raw message
    assert counts["/scene"] == counts["/formation/scene"] == SLOTS
    assert all(counts[f"/vehicle/{s}/location"] == SLOTS for s in SYSIDS)
    assert counts["/events"] == counts["/log"] == 3


@pytest.mark.process
def test_decoded_channels_hold_each_frame_once_as_json_of_its_dialect_schema(run: Run) -> None:
    decoded = [m for m in messages(run.path) if m[1].message_encoding == "json"]
    by_topic: dict[str, list] = {}
    for schema, channel, message in decoded:
        by_topic.setdefault(channel.topic, []).append(json.loads(message.data))
        if not channel.topic.startswith("/mavlink/"):
            continue
        msgname = channel.topic.rsplit("/", 1)[1]
        assert schema.encoding == "jsonschema" and schema.name == f"mavlink.{msgname}"
        properties = json.loads(schema.data)["properties"]
        document = json.loads(message.data)
        assert document.keys() == properties.keys()
        for name, value in document.items():
            expected = properties[name]["type"]
            assert _json_type(value) in (expected if isinstance(expected, list) else [expected])
    for s in SYSIDS:
        states = by_topic[f"/mavlink/{s}/FORMATION_STATE"]
        assert [d["slot"] for d in states] == list(range(run.states_sent[s]))  # no relay copies
        assert states[0]["header"] == {
            "system_id": s,
            "component_id": 1,
            "sequence": 1,
            "signed": False,
        }
        assert len(by_topic[f"/mavlink/{s}/HEARTBEAT"]) == 1
    ticks = by_topic["/mavlink/255/FORMATION_TICK"]
    assert [d["slot"] for d in ticks] == list(range(SLOTS))  # one per broadcast
    follows = by_topic["/mavlink/255/FORMATION_FOLLOW"]
    assert [(d["target_system"], d["offset_x"]) for d in follows] == [(s, s) for s in SYSIDS]


def _json_type(value: object) -> str:
    if value is None:
        return "null"
    return {
        bool: "boolean",
        int: "integer",
        float: "number",
        str: "string",
        dict: "object",
        list: "array",
    }[type(value)]


def test_every_dialect_message_has_a_schema() -> None:
    for cls in dialect.mavlink_map.values():
        schema = schemas.message_schema(cls)
        assert schema["title"] == f"mavlink.{cls.msgname}"
        assert list(schema["properties"]) == ["header", *cls.fieldnames]
    state = schemas.message_schema(dialect.MAVLink_formation_state_message)["properties"]
    assert state["x"]["description"] == "float, unit m"
    assert state["flags"]["description"] == "uint8_t, bitmask FORMATION_STATE_FLAGS"
    assert state["slot"] == {
        "type": "integer",
        "minimum": 0,
        "maximum": 2**32 - 1,
        "description": "uint32_t",
    }
    text = schemas.message_schema(dialect.MAVLink_statustext_message)["properties"]["text"]
    assert text["type"] == "string" and text["maxLength"] == 50


def _example(cls) -> dict:
    """Field values for every field of a message class, different per field."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    values = {}
    for i, (name, ctype) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        one = 0.25 * (i + 1) if ctype in ("float", "double") else (i + 1) % 100
        if ctype == "char":
            values[name] = b"ab"[: max(lengths[name], 1)]
        elif lengths[name]:
            values[name] = [one] * lengths[name]
        else:
            values[name] = one
    return values


def test_every_dialect_message_decodes_as_pymavlink_decodes_it() -> None:
    mav = dialect.MAVLink(None, srcSystem=7, srcComponent=8)
    decoder = Decoder()
    for cls in dialect.mavlink_map.values():
        frame = cls(**_example(cls)).pack(mav)
        expected = dialect.MAVLink(None).decode(bytearray(frame)).to_dict()
        del expected["mavpackettype"]
        got_cls, document = decoder.json(frame)
        document = json.loads(document)
        assert got_cls is cls
        header = {"system_id": 7, "component_id": 8, "sequence": 0, "signed": False}
        assert document.pop("header") == header
        assert document == expected, cls.msgname


def test_a_mavlink1_frame_decodes_as_its_mavlink2_twin() -> None:
    """ArduPilot's first frames may be MAVLink 1: recorded, they read as any other."""
    position = dialect.MAVLink_global_position_int_message(
        5, 473977420, 85455940, 488, 10, 0, 0, 0, 9
    )
    status = dialect.MAVLink_statustext_message(2, b"Arm: Need Position Estimate")
    for msg in (position, status):
        v1, v2 = (dialect.MAVLink(None, srcSystem=7, srcComponent=8) for _ in range(2))
        decoded = Decoder().json(msg.pack(v1, force_mavlink1=True))
        assert decoded is not None and decoded == Decoder().json(msg.pack(v2))


def test_nan_fields_become_null() -> None:
    mav = dialect.MAVLink(None, srcSystem=255, srcComponent=190)
    command = dialect.MAVLink_command_long_message(1, 1, 400, 0, 1, float("nan"), 0, 0, 0, 0, 0)
    _, document = Decoder().json(command.pack(mav))
    assert json.loads(document)["param1"] == 1.0 and json.loads(document)["param2"] is None


@pytest.mark.process
def test_the_3d_scene_is_a_foxglove_scene_update(run: Run) -> None:
    scenes = messages(run.path, ["/scene"])
    schema, channel, message = scenes[-1]
    assert (schema.name, schema.encoding, channel.message_encoding) == (
        "foxglove.SceneUpdate",
        "jsonschema",
        "json",
    )
    update = json.loads(message.data)
    entities = {e["id"]: e for e in update["entities"]}
    assert set(entities) == {"vehicles", "goals", "slots", "assignment", "references"}
    for entity in entities.values():
        assert entity.keys() == SCENE_ENTITY_FIELDS
        assert entity["frame_id"] == foxglove.FRAME_ID
        assert entity["timestamp"]["sec"] * 10**9 + entity["timestamp"]["nsec"] == message.log_time
    vehicles = entities["vehicles"]
    centres = [
        (p["pose"]["position"]["x"], p["pose"]["position"]["y"]) for p in vehicles["spheres"]
    ]
    assert centres == [(100.0 * s + 0.125, -40.0 * (SLOTS - 1)) for s in SYSIDS]
    assert [p["pose"]["position"]["z"] for p in vehicles["spheres"]] == [5.0 * s for s in SYSIDS]
    goals = [c["pose"]["position"]["z"] for c in entities["goals"]["cubes"]]
    assert goals == [5.0 * s for s in SYSIDS]  # each at its vehicle's altitude
    assert [t["text"] for t in vehicles["texts"]] == ["1", "2", "3"]
    (lines,) = entities["references"]["lines"]
    assert lines["type"] == 2 and len(lines["points"]) == 4  # LINE_LIST: 2 -> 1, 3 -> 1
    (assignment,) = entities["assignment"]["lines"]
    assert len(assignment["points"]) == 2 * len(SYSIDS)
    compact = json.loads(messages(run.path, ["/formation/scene"])[-1][2].data)
    assert compact["references"] == [{"system": 2, "reference": 1}, {"system": 3, "reference": 1}]


@pytest.mark.process
def test_each_vehicle_has_a_location_fix_per_scene_that_converts_back_to_its_position(
    run: Run,
) -> None:
    compact = {m.log_time: json.loads(m.data) for _, _, m in messages(run.path, [SCENE_TOPIC])}
    for s in SYSIDS:
        fixes = messages(run.path, [f"/vehicle/{s}/location"])
        assert len(fixes) == SLOTS
        schema, channel, _ = fixes[0]
        assert (schema.name, schema.encoding, channel.message_encoding) == (
            "foxglove.LocationFix",
            "jsonschema",
            "json",
        )
        assert json.loads(schema.data) == foxglove.LOCATION_FIX_SCHEMA
        for _, _, message in fixes:
            fix = json.loads(message.data)
            assert fix.keys() == json.loads(schema.data)["properties"].keys()
            assert fix["frame_id"] == f"vehicle/{s}"
            assert fix["altitude"] == pytest.approx(ORIGIN.altitude + 5.0 * s, abs=1e-3)
            assert fix["timestamp"]["sec"] * 10**9 + fix["timestamp"]["nsec"] == message.log_time
            assert fix["position_covariance_type"] == 0  # UNKNOWN
            (known,) = [p for p in compact[message.log_time]["positions"] if p["system"] == s]
            north, east, _ = to_local(ORIGIN, fix["latitude"], fix["longitude"])
            assert np.hypot(north - known["x"], east - known["y"]) < 1e-6
            assert abs(fix["latitude"] - ORIGIN.latitude) < 0.01  # 1.1 km
            assert abs(fix["longitude"] - ORIGIN.longitude) < 0.01


@pytest.mark.process
def test_a_scene_may_name_vehicles_beyond_mavlink_system_ids(tmp_path: Path) -> None:
    path = tmp_path / "wide.mcap"
    with Recorder(path) as recorder:
        recorder.scene(
            time.time(), {7: (1.0, 2.0), 1000: (3.0, 4.0)}, {1000: (0.0, 0.0)}, [], {}, {}
        )
    assert read_recording(path).scenes[0].positions == {7: (1.0, 2.0), 1000: (3.0, 4.0)}
    ((_, _, message),) = messages(path, ["/vehicle/1000/location"])
    assert json.loads(message.data)["frame_id"] == "vehicle/1000"
    system = schemas.SCENE["properties"]["positions"]["items"]["properties"]["system"]
    assert system["minimum"] == 0 and "maximum" not in system


@pytest.mark.process
def test_events_and_their_log_lines(run: Run) -> None:
    events = [json.loads(m.data) for _, _, m in messages(run.path, ["/events"])]
    assert [e["kind"] for e in events] == ["phase_started", "phase_finished", "vehicle_lost"]
    assert events[1]["data"]["min_separation"] == "inf"  # JSON has no infinity
    logs = [json.loads(m.data) for _, _, m in messages(run.path, ["/log"])]
    assert [line["level"] for line in logs] == [2, 2, 3]
    assert logs[2]["message"] == "vehicle_lost: system=3"


@pytest.mark.process
def test_metadata_names_the_run_and_the_dialect(run: Run) -> None:
    with open(run.path, "rb") as file:
        (record,) = [m for m in make_reader(file).iter_metadata() if m.name == "formation"]
    meta = record.metadata
    assert meta["command_line"] == "formation fly --seed 5"
    assert json.loads(meta["parameters"]) == {"vehicles": 3, "radius": 2.5}
    assert meta["seed"] == "5" and meta["dialect"] == "formation"
    assert meta["origin"] == "-33.9,18.4,12.0"
    assert read_recording(run.path).origin == ORIGIN
    assert origin_of({}) == DEFAULT_ORIGIN  # a recording made before the origin was recorded
    with pytest.raises(FormationError, match="the recording's origin is damaged: expected LAT"):
        origin_of({"origin": "47.4;8.5"})
    assert meta["pymavlink_version"] == "2.4.50" and meta["formation_gcs_version"]
    xml = Path(dialect.__file__).parents[1] / "formation.xml"
    assert meta["dialect_xml_sha256"] == hashlib.sha256(xml.read_bytes()).hexdigest()
    assert meta["dialect_includes"] == "common.xml standard.xml minimal.xml"


@pytest.mark.process
def test_calls_after_close_are_ignored(tmp_path: Path) -> None:
    recorder = Recorder(tmp_path / "a" / "b.mcap")
    recorder.event(1.0, "plan_computed", {})
    recorder.close()
    recorder.close()
    recorder.event(2.0, "late", {})
    recorder.frame("rx", 2.0, ("127.0.0.1", 1), b"\xfd", None)
    recording = read_recording(tmp_path / "a" / "b.mcap")
    assert recording.finished and [e.kind for e in recording.events] == ["plan_computed"]


@pytest.mark.process
def test_frames_from_another_thread_than_the_events_are_all_recorded(tmp_path: Path) -> None:
    """The station's beacon thread sends (and so records) frames while its loop records events."""
    count, frame = (
        20_000,
        bytes(heartbeat(dialect.MAV_TYPE_GCS).pack(dialect.MAVLink(None, GCS_SYSID, GCS_COMPID))),
    )
    with Recorder(tmp_path / "run.mcap") as recorder:

        def send() -> None:
            for i in range(count):
                recorder.frame("tx", 1.0 + i * 1e-6, ("127.0.0.1", 1), frame, None)

        sender = threading.Thread(target=send)
        sender.start()
        for i in range(count):
            recorder.event(1.0 + i * 1e-6, "tick", {"i": i})
        sender.join()
    recording = read_recording(tmp_path / "run.mcap")
    assert recording.finished and not recording.problems
    assert len(recording.frames) == count
    assert [event.data["i"] for event in recording.events] == list(range(count))


def test_an_unwritable_path_is_a_formation_error(tmp_path: Path) -> None:
    with pytest.raises(FormationError, match="cannot write recording"):
        Recorder(tmp_path)  # a directory


def test_log_path_is_in_logs_with_the_time() -> None:
    from datetime import datetime

    path = log_path(now=datetime(2025, 3, 4, 5, 6, 7, 890000))
    assert path == Path("logs/formation-20250304-050607-890.mcap")


@pytest.mark.process
def test_a_signal_the_process_was_started_ignoring_stays_ignored(tmp_path: Path) -> None:
    before = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as in the background of a script
    try:
        with Recorder(tmp_path / "run.mcap") as recorder:
            finish_on_signals(recorder, (signal.SIGINT,))
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            recorder.event(time.time(), "still", {})
    finally:
        signal.signal(signal.SIGINT, before)
    assert [event.kind for event in read_recording(tmp_path / "run.mcap").events] == ["still"]


@pytest.mark.process
def test_the_fence_is_in_the_metadata_every_scene_and_on_the_map(tmp_path: Path) -> None:
    path = tmp_path / "fenced.mcap"
    fence = Fence(((-50.0, -40.0), (60.0, -40.0), (60.0, 70.0), (-50.0, 70.0)), 30.0)
    with Recorder(path, origin=ORIGIN, fence=fence) as recorder:
        for k in range(2):
            recorder.scene(time.time(), {1: (float(k), 0.0)}, {}, [], {}, {1: 10.0})
    recording = read_recording(path)
    assert fence_of(recording.metadata) == fence
    assert recording.scenes[-1].altitudes == {1: 10.0}
    updates = [json.loads(m.data) for _, _, m in messages(path, ["/scene"])]
    assert len(updates) == 2
    for update in updates:
        (drawn,) = [e for e in update["entities"] if e["id"] == "fence"]
        ground, ceiling = drawn["lines"]
        assert ground["type"] == ceiling["type"] == 1  # LINE_LOOP
        corners = [(p["x"], p["y"]) for p in ground["points"]]
        assert corners == list(fence.vertices)
        assert {p["z"] for p in ground["points"]} == {0.0}
        assert {p["z"] for p in ceiling["points"]} == {30.0}
    maps = messages(path, ["/fence"])
    assert len(maps) == 2 and maps[0][0].name == "foxglove.GeoJSON"
    (feature,) = json.loads(json.loads(maps[-1][2].data)["geojson"])["features"]
    ring = feature["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1] and len(ring) == 5
    for (longitude, latitude), corner in zip(
        ring, (*fence.vertices, fence.vertices[0]), strict=True
    ):
        north, east, _ = to_local(ORIGIN, latitude, longitude)
        assert np.hypot(north - corner[0], east - corner[1]) < 1e-6


@pytest.mark.process
def test_a_recording_without_a_fence_draws_none(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    with Recorder(path) as recorder:
        recorder.scene(time.time(), {1: (0.0, 0.0)}, {}, [], {}, {})
    assert fence_of(read_recording(path).metadata) is None
    update = json.loads(messages(path, ["/scene"])[0][2].data)
    assert "fence" not in {e["id"] for e in update["entities"]}
    assert messages(path, ["/fence"]) == []
