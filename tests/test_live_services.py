"""The operator's commands as services of the live view (gcs/live/services.py), called over the
network by a client of the published protocol (gcs/live/client.py) as Foxglove's Service Call
panel calls them; and the layout's Service Call panels."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from gcs.control.requests import COMMANDS
from gcs.live.client import FoxgloveClient
from gcs.live.server import LiveView
from gcs.live.services import service_name

LAYOUT = Path(__file__).parents[1] / "docs" / "foxglove-layout.json"
WAIT_S = 10.0
SENDER = re.compile(r"foxglove client \d+")
FOXGLOVE_FIELDS = {"boolean", "string", "number", "integer"}
"""The types Foxglove's JSON-schema reader takes for a property, with object and array."""


class Station:
    """The station's call, played by the test: records each request and its sender and answers
    it, every vehicle named accepted; a request with "wait" waits until released, one with
    "fail" raises."""

    def __init__(self) -> None:
        self.got: list[tuple[dict, str]] = []
        self.waiting = threading.Event()
        self.release = threading.Event()

    def __call__(self, request: dict, sender: str) -> dict:
        self.got.append((request, sender))
        if request.get("wait"):
            self.waiting.set()
            self.release.wait(WAIT_S)
        if request.get("fail"):
            raise RuntimeError("the station is gone")
        vehicles = request.get("vehicles")
        named = vehicles if isinstance(vehicles, list) else [1, 2]
        results = {str(v): {"result": "accepted", "reason": None} for v in named}
        return {"command": request["command"], "ok": True, "results": results}


@pytest.fixture(name="station")
def station_fixture() -> Station:
    return Station()


@pytest.fixture(name="live")
def live_fixture(station: Station) -> Iterator[LiveView]:
    view = LiveView("127.0.0.1", 0)
    view.offer_commands(station, COMMANDS)
    yield view
    station.release.set()
    view.close()


@pytest.fixture(name="client")
def client_fixture(live: LiveView) -> Iterator[FoxgloveClient]:
    with FoxgloveClient(live.url) as client:
        client.wait_for_services(map(service_name, COMMANDS))
        yield client


def call(client: FoxgloveClient, command: str, request: object) -> dict:
    """The reply to a request (a JSON document, or bytes as they are) to a command's service."""
    payload = request if isinstance(request, bytes) else json.dumps(request).encode()
    return json.loads(client.call_service(service_name(command), payload, WAIT_S))


def foxglove_reads(schema: dict) -> bool:
    """Whether Foxglove's JSON-schema reader takes schema (else it refuses the service): an
    object whose every property has one type of its own, its objects' and arrays' likewise."""
    if schema.get("type") != "object" or not isinstance(schema.get("properties"), dict):
        return False
    for field in schema["properties"].values():
        if field.get("type") == "array":
            field = field["items"]
        if field.get("type") not in FOXGLOVE_FIELDS and not foxglove_reads(field):
            return False
    return True


def test_each_command_is_a_json_service_advertised_also_to_clients_connected_before():
    live = LiveView("127.0.0.1", 0)
    try:
        with FoxgloveClient(live.url) as early:
            live.offer_commands(Station(), COMMANDS)
            services = early.wait_for_services(map(service_name, COMMANDS))
            with FoxgloveClient(live.url) as late:
                assert late.wait_for_services(services) == services
            assert "services" in early.server_info["capabilities"]
            assert "json" in early.server_info["supportedEncodings"]  # else Foxglove calls none
    finally:
        live.close()
    assert sorted(services) == sorted(f"/formation/{command}" for command in COMMANDS)
    for service in services.values():
        for part in service["request"], service["response"]:
            assert (part["encoding"], part["schemaEncoding"]) == ("json", "jsonschema")
            assert foxglove_reads(json.loads(part["schema"]))


def test_a_call_reaches_the_station_and_its_reply_comes_back(client, station):
    request = {"command": "kill", "shape": "circle", "mode": "center", "vehicles": [1, 2]}
    accepted = {"result": "accepted", "reason": None}
    reply = call(client, "convert", request)
    assert reply == {"command": "convert", "ok": True, "results": {"1": accepted, "2": accepted}}
    [(got, sender)] = station.got
    assert got == {**request, "command": "convert"}  # the service names the command
    assert SENDER.fullmatch(sender)


@pytest.mark.parametrize(
    "payload, error",
    [
        (b"{not json", "the request is not JSON"),
        (b"", "the request is not JSON"),
        (b"\xff\xfe{}", "the request is not JSON"),
        (b"[1, 2]", "the request must be a JSON object, not [1, 2]"),
        (b'"all"', "the request must be a JSON object"),
    ],
)
def test_a_malformed_request_gets_an_error_reply_and_the_server_keeps_serving(
    client, station, payload, error
):
    reply = call(client, "hold", payload)
    assert reply.keys() == {"ok", "error", "id"} and reply["ok"] is False
    assert reply["error"].startswith(error)
    assert station.got == []
    assert call(client, "hold", {"vehicles": "all"})["ok"] is True


def test_a_station_that_fails_gets_an_error_reply_and_the_server_keeps_serving(client, station):
    reply = call(client, "land", {"vehicles": "all", "fail": True})
    error = "the station failed: RuntimeError: the station is gone"
    assert reply == {"ok": False, "error": error, "id": None}
    assert call(client, "land", {"vehicles": "all"})["ok"] is True


def test_a_call_waiting_for_the_station_holds_up_neither_other_calls_nor_the_channels(
    live, client, station
):
    client.wait_for(["/events"])
    client.subscribe(["/events"])
    assert live.wait_for_subscriptions(1, WAIT_S)
    waiting = client.send_call(service_name("hold"), b'{"vehicles": "all", "wait": true}')
    assert station.waiting.wait(WAIT_S)
    assert call(client, "status", {"vehicles": [3]})["results"] == {
        "3": {"result": "accepted", "reason": None}
    }
    live.event(time.time(), "vehicle_lost", {"vehicle": 3})
    message = client.receive(WAIT_S)
    assert message is not None and message.json()["kind"] == "vehicle_lost"
    station.release.set()
    assert json.loads(client.response(waiting, WAIT_S))["command"] == "hold"


# -- the layout -------------------------------------------------------------------------------


def test_the_layouts_service_call_panels_call_services_the_server_offers(client, station):
    panels = {
        key: panel
        for key, panel in json.loads(LAYOUT.read_text())["configById"].items()
        if key.startswith("CallService!")
    }
    assert {key.split("!")[1] for key in panels} == {"hold", "resume", "return", "land"}
    for key, panel in panels.items():
        command = key.split("!")[1]
        assert panel["serviceName"] == service_name(command) in client.services
        assert json.loads(panel["requestPayload"]) == {"vehicles": "all"}
        assert panel["timeoutSeconds"] > WAIT_S  # the station answers within about 10 s
        assert call(client, command, json.loads(panel["requestPayload"]))["ok"] is True
    assert [request for request, _ in station.got] == [
        {"command": key.split("!")[1], "vehicles": "all"} for key in panels
    ]
