"""The live view in Foxglove, watched by a client of the published protocol (gcs/live/client.py):
a LiveView in this process; `formation launch --live` flying real vehicle processes, compared
with its recording; the layout; bad input."""

from __future__ import annotations

import json
import re
import socket
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from harness import formation
from mcap.reader import make_reader

from gcs.evaluation.report import REPORT_NAMES
from gcs.live.client import SUBPROTOCOLS, FoxgloveClient, Message
from gcs.live.server import LiveView
from gcs.recording.channels import SCHEMAS
from gcs.recording.decoded import Decoder
from gcs.recording.wire import DROPPED, RAW_TOPIC, RawFrame, parse_entries
from gcs.station.observer import EventKind
from protocol.geodetic import Origin, to_local
from protocol.mavlink import dialect

ROOT = Path(__file__).parents[1]
LAYOUT = ROOT / "docs" / "foxglove-layout.json"
PEER = ("127.0.0.1", 14600)
GARBAGE = b"\xfd\x09garbage, not a frame"
WAIT_S = 10.0


@pytest.fixture(name="live")
def live_fixture() -> Iterator[LiveView]:
    view = LiveView("127.0.0.1", 0)
    yield view
    view.close()


def watching(live: LiveView, topics: list[str]) -> FoxgloveClient:
    """A client of live subscribed to these topics, once the server holds the subscriptions."""
    client = FoxgloveClient(live.url)
    client.wait_for(topics)
    client.subscribe(topics)
    assert live.wait_for_subscriptions(len(topics), WAIT_S)
    return client


def state_frame(sysid: int, slot: int) -> tuple[bytes, object]:
    """A FORMATION_STATE frame from sysid, and its message as the link parses it."""
    mav = dialect.MAVLink(None, srcSystem=sysid, srcComponent=1)
    raw = dialect.MAVLink_formation_state_message(slot, 1, 1.5, -2.5, 2.0, -2.0, 3).pack(mav)
    return raw, dialect.MAVLink(None).decode(bytearray(raw))


def every(client: FoxgloveClient) -> list[Message]:
    """Every message until the server closes the connection."""
    messages = []
    while (message := client.receive(timeout=120)) is not None:
        messages.append(message)
    return messages


# -- a LiveView in this process ---------------------------------------------------------------


def test_the_server_speaks_the_protocol_and_advertises_the_recordings_channels(live):
    with FoxgloveClient(live.url) as client:
        advertised = client.wait_for([*SCHEMAS, RAW_TOPIC])
        assert client.subprotocol in SUBPROTOCOLS
        assert client.server_info["op"] == "serverInfo"
    for topic, schema in SCHEMAS.items():
        channel = advertised[topic]
        assert (channel["encoding"], channel["schemaEncoding"]) == ("json", "jsonschema")
        assert channel["schemaName"] == schema["title"]
        assert json.loads(channel["schema"]) == schema
    assert advertised[RAW_TOPIC]["encoding"] == "mavlink.raw"


def test_a_decoded_channel_appears_with_its_first_frame_and_carries_the_recordings_json(live):
    first, msg = state_frame(3, 0)
    live.frame("rx", time.time(), PEER, first, msg)
    topic = "/mavlink/3/FORMATION_STATE"
    with watching(live, [topic]) as client:
        assert client.channels[topic]["schemaName"] == "mavlink.FORMATION_STATE"
        second, msg = state_frame(3, 1)
        now = time.time()
        live.frame("rx", now, PEER, second, msg)
        message = client.receive(WAIT_S)
    assert message is not None and message.topic == topic
    assert message.data == Decoder().json(second)[1]
    assert message.log_time == int(now * 1e9)
    assert message.json()["slot"] == 1 and message.json()["header"]["system_id"] == 3


def test_every_event_reaches_the_log_whatever_its_kind(live):
    with watching(live, ["/events", "/log"]) as client:
        live.event(time.time(), EventKind.VEHICLE_LOST, {"vehicle": 2, "silent_s": 1.25})
        live.event(time.time(), "failsafe_entered", {"vehicle": 4, "at": np.float32(1.5)})
        got = [client.receive(WAIT_S) for _ in range(4)]
    logs = [m.json() for m in got if m.topic == "/log"]
    events = [m.json() for m in got if m.topic == "/events"]
    assert [line["message"] for line in logs] == [
        "vehicle_lost: vehicle=2, silent_s=1.25",
        "failsafe_entered: vehicle=4, at=1.5",
    ]
    assert logs[0]["level"] == 3  # WARNING
    assert events[1] == {"kind": "failsafe_entered", "data": {"vehicle": 4, "at": 1.5}}


def test_a_malformed_frame_is_served_raw_as_dropped_and_never_decoded(live):
    with watching(live, [RAW_TOPIC, "/scene"]) as client:
        now = time.time()
        live.frame("rx", now, PEER, GARBAGE, None)
        live.scene(now, {1: (1.0, 2.0)}, {1: (3.0, 4.0)}, [(3.0, 4.0)], {}, {1: 10.0})
        got = {m.topic: m for m in (client.receive(WAIT_S), client.receive(WAIT_S))}
        assert not any(
            topic.startswith("/mavlink/") for topic in client.channels if topic != RAW_TOPIC
        )
    assert parse_entries(got[RAW_TOPIC].data, {}) == [
        RawFrame(int(now * 1e9), DROPPED, PEER, GARBAGE)
    ]
    vehicles = next(e for e in got["/scene"].json()["entities"] if e["id"] == "vehicles")
    assert [s["pose"]["position"]["x"] for s in vehicles["spheres"]] == [1.0]


def test_each_vehicle_gets_a_location_channel_with_its_first_scene():
    origin = Origin(60.0, -150.0, 30.0)
    live = LiveView("127.0.0.1", 0, origin=origin)
    try:
        live.scene(time.time(), {4: (10.0, -20.0)}, {}, [], {}, {})
        with watching(live, ["/vehicle/4/location"]) as client:
            channel = client.channels["/vehicle/4/location"]
            assert (channel["schemaName"], channel["encoding"]) == ("foxglove.LocationFix", "json")
            now = time.time()
            live.scene(now, {4: (12.5, -20.0), 300: (0.0, 0.0)}, {}, [], {}, {})
            message = client.receive(WAIT_S)
            client.wait_for(["/vehicle/300/location"])  # a newcomer is advertised
    finally:
        live.close()
    assert message is not None and message.topic == "/vehicle/4/location"
    assert message.log_time == int(now * 1e9)
    fix = message.json()
    north, east, _ = to_local(origin, fix["latitude"], fix["longitude"])
    assert abs(north - 12.5) < 1e-6 and abs(east + 20.0) < 1e-6
    assert fix["altitude"] == 30.0 and fix["frame_id"] == "vehicle/4"


# -- the layout -------------------------------------------------------------------------------


def panel_ids(tree) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    return panel_ids(tree["first"]) + panel_ids(tree["second"])


def test_the_layout_shows_what_the_live_view_serves():
    layout = json.loads(LAYOUT.read_text())
    panels = layout["configById"]
    assert sorted(panel_ids(layout["layout"])) == sorted(panels)
    kinds = {panel_id.split("!")[0] for panel_id in panels}
    # the CallService panels: test_live_services.py
    assert kinds == {"3D", "CallService", "Plot", "RosOut", "map"}
    # The Map panel shows every foxglove.LocationFix topic, each in its own colour; these are
    # the fields of its config (foxglove/studio, panels/Map/config.ts).
    assert panels["map!swarm"].keys() <= {
        "foxglovePanelTitle", "center", "customTileUrl", "disabledTopics", "followTopic",
        "layer", "topicColors", "zoomLevel", "maxNativeZoom",
    }  # fmt: skip
    assert panels["map!swarm"]["disabledTopics"] == [] and panels["map!swarm"]["layer"] == "map"
    scene = panels["3D!formation"]
    assert list(scene["topics"]) == ["/scene"] and scene["followTf"] == "formation"
    assert panels["RosOut!events"]["topicToRender"] == "/log"
    plotted = [
        p["value"]
        for key, panel in panels.items()
        if key.startswith("Plot")
        for p in panel["paths"]
    ]
    pattern = re.compile(r'(/\w+)\{kind=="(\w+)"\}\.data\.(\w+)')
    fields = []
    for path in plotted:
        topic, kind, field = pattern.fullmatch(path).groups()
        assert topic in SCHEMAS and kind == EventKind.PHASE_FINISHED and field in REPORT_NAMES
        fields.append(field)
    assert sorted(fields) == ["formation_bias", "min_separation"]


# -- processes --------------------------------------------------------------------------------


def served_at(child) -> str:
    return re.search(r"ws://\S+", child.stderr.wait(lambda s: "serving Foxglove at" in s))[0]


def recorded(path: Path, topics: set[str]) -> dict[str, Counter]:
    """The recording's messages of these topics: per topic, (log time, data) counted."""
    out: dict[str, Counter] = {topic: Counter() for topic in topics}
    with open(path, "rb") as file:
        for _, channel, message in make_reader(file).iter_messages(topics=sorted(topics)):
            out[channel.topic][message.log_time, message.data] += 1
    return out


def served(messages: list[Message]) -> dict[str, Counter]:
    """Messages received: per topic, (log time, data) counted."""
    out: dict[str, Counter] = {}
    for message in messages:
        out.setdefault(message.topic, Counter())[message.log_time, message.data] += 1
    return out


@pytest.mark.process
def test_launch_serves_the_scene_telemetry_and_events_as_the_vehicles_fly(spawn, tmp_path):
    launch = spawn("launch", "--vehicles=4", "--slot-rate=20", "--live", "127.0.0.1:0", "--json")
    topics = ["/scene", "/log", "/mavlink/1/FORMATION_STATE", "/vehicle/1/location"]
    with FoxgloveClient(served_at(launch)) as client:
        client.follow = topics.__contains__
        client.wait_for(["/scene", "/log"])
        client.subscribe(t for t in topics if t in client.channels)
        messages = every(client)
    assert launch.wait() == 0, "\n".join(launch.stderr.lines)
    by_topic: dict[str, list[Message]] = {t: [m for m in messages if m.topic == t] for t in topics}
    assert all(by_topic.values()), {t: len(m) for t, m in by_topic.items()}
    scenes = [m.json() for m in by_topic["/scene"]]
    spheres = [next(e for e in s["entities"] if e["id"] == "vehicles")["spheres"] for s in scenes]
    assert {len(s) for s in spheres} == {4}
    assert spheres[0] != spheres[-1]  # they flew
    lines = [m.json()["message"] for m in by_topic["/log"]]
    assert sum(line.startswith("phase_finished") for line in lines) == 5
    states = [m.json() for m in by_topic["/mavlink/1/FORMATION_STATE"]]
    assert {s["header"]["system_id"] for s in states} == {1} and len(states) > 50
    fixes = by_topic["/vehicle/1/location"]  # from its first scene on, once subscribed
    scene_times = [m.log_time for m in by_topic["/scene"]]
    assert [m.log_time for m in fixes] == scene_times[len(scene_times) - len(fixes) :]
    assert fixes[0].json()["frame_id"] == "vehicle/1"
    log = tmp_path / json.loads(launch.stdout.lines[-1])["log"]
    file = recorded(log, set(topics))
    assert all(got <= file[topic] for topic, got in served(messages).items())  # the same bytes


def test_live_on_a_port_in_use_is_one_line_and_status_2(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        for command in (
            ["gcs", "--listen", "udpin:127.0.0.1:0", "--vehicles", "4"],
            ["launch", "--vehicles", "4"],
        ):
            done = formation(*command, "--live", f"127.0.0.1:{port}")
            assert done.returncode == 2
            assert done.stderr == (
                f"formation {command[0]}: error: cannot serve Foxglove on 127.0.0.1:{port}: "
                "address already in use\n"
            )
    assert not (tmp_path / "logs").exists()  # nothing started, nothing recorded


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("8765", "expected HOST:PORT, got '8765'"),
        (":8765", "expected HOST:PORT, got ':8765'"),
        ("127.0.0.1:http", "expected a port from 0 to 65535, got 'http'"),
        ("127.0.0.1:65536", "expected a port from 0 to 65535, got '65536'"),
    ],
)
def test_a_bad_live_address_is_one_line_and_status_2(address, message):
    done = formation("gcs", f"--live={address}")
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and message in done.stderr
