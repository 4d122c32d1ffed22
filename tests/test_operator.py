"""The operator's commands: requests checked as data, the agenda they change, and whole stations
commanded while they fly vehicles served by threads over loopback Links (the control endpoint a
real TCP socket)."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import re
import socket
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from harness import LOW_ALTITUDE_M, Events, until

from gcs.commands.ctl import status_table
from gcs.control.client import AsyncControl, Control, ControlError
from gcs.control.endpoint import MAX_LINE_BYTES, ControlEndpoint
from gcs.control.requests import ALL, Action, parse_request
from gcs.planning.modes import Mode
from gcs.planning.scenario import Command, Scenario, Step, Wait, load_scenario
from gcs.station import Station, StationConfig
from gcs.station.agenda import Agenda, ReturnHome, check_commands
from gcs.station.observer import EventKind
from protocol.errors import InputError
from protocol.mavlink import StateFlag
from vehicle_sim.paper import random_start
from vehicle_sim.vehicle import VehicleConfig

RATE = 20.0

# -- requests as data ----------------------------------------------------------------------------


def test_a_request_is_checked_whole_and_names_what_is_wrong():
    cases = {
        "a JSON object": [1, 2],
        "unknown command 'fly'": {"command": "fly"},
        "unknown options ['speed']": {"command": "hold", "speed": 3},
        "vehicles must be 'all'": {"command": "hold", "vehicles": [0]},
        "a shape is needed": {"command": "convert"},
        "mode must be leader or center": {"command": "convert", "shape": "line", "mode": "x"},
        "center must be [x, y]": {"command": "convert", "shape": "line", "center": [1]},
        "a leader is given only in leader mode": {
            "command": "convert", "shape": "line", "leader": 2,
        },
        "area must be a positive": {"command": "convert", "shape": "line", "area": -1},
        "a name must be a word": {"command": "group", "name": "a b", "vehicles": [1]},
        "takeoff: altitude must be > 0": {"command": "takeoff", "altitude": 0},
        "at most 500 m": {"command": "takeoff", "altitude": 501},
    }  # fmt: skip
    for message, data in cases.items():
        with pytest.raises(InputError, match=message.replace("[", r"\[").replace("]", r"\]")):
            parse_request(data)


def test_vehicles_are_all_by_default_a_group_or_ids():
    assert parse_request({"command": "hold"}).vehicles == ALL
    assert parse_request({"command": "hold", "vehicles": "left"}).vehicles == "left"
    assert parse_request({"command": "land", "vehicles": [3, 1, 3]}).vehicles == (1, 3)
    for bad in ([], [True], ["1"], "", 2):
        with pytest.raises(InputError, match="vehicles must be"):
            parse_request({"command": "hold", "vehicles": bad})


def test_a_kill_is_taken_only_confirmed_and_for_all_only_named_twice():
    with pytest.raises(InputError, match="refused without confirm"):
        parse_request({"command": "kill", "vehicles": [2]})
    assert parse_request({"command": "kill", "vehicles": [2], "confirm": True}).vehicles == (2,)
    with pytest.raises(InputError, match="confirm with 'all' as well"):
        parse_request({"command": "kill", "vehicles": "all", "confirm": True})
    request = parse_request({"command": "kill", "vehicles": "all", "confirm": "all"})
    assert request.command == Action.KILL and request.vehicles == ALL


def test_a_conversion_request_keeps_its_shape_mode_and_targets():
    data = {"command": "convert", "shape": "circle", "mode": "leader", "leader": 4, "id": 7}
    request = parse_request(data)
    assert (request.shape, request.mode, request.leader, request.id) == ("circle", "leader", 4, 7)


# -- the agenda ----------------------------------------------------------------------------------


def test_the_agenda_flies_an_operators_conversion_first_then_goes_on():
    agenda = Agenda(started=False)
    agenda.load([Step("square"), Step("line")], 1000.0)
    assert agenda.waiting and agenda.state == "waiting for start"
    agenda.started = True
    assert agenda.next_item() == Step("square")
    agenda.convert(Step("circle"))
    assert agenda.interrupted == "convert"
    assert agenda.next_item() == Step("circle") and agenda.interrupted is None
    assert agenda.next_item() == Step("line") and agenda.next_item() is None


def test_pause_waits_between_steps_next_goes_on_return_and_abort_end_the_scenario():
    agenda = Agenda()
    agenda.load([Step("square"), Step("line")], 1000.0)
    agenda.paused = True
    assert agenda.waiting and agenda.state == "paused"
    agenda.skip()
    assert not agenda.waiting and agenda.next_item() == Step("square")
    agenda.return_home()
    assert agenda.land_all and agenda.next_item() == ReturnHome() and agenda.next_item() is None
    agenda.load([Step("square")], 1000.0)
    agenda.abort()
    assert agenda.state == "aborted" and agenda.next_item() is None


# -- a station commanded as it flies -------------------------------------------------------------


def starts(n: int, seed: int) -> np.ndarray:
    return random_start(n, seed)


def flying_station(fleet, hub, n: int, steps, **config) -> tuple[list, Station, Events, dict]:
    """A station flying own-rule vehicles in real time, run on a thread; its outcome in the
    dict (results, or the error) once the run is over."""
    start = starts(n, 3)
    vehicles = fleet(
        [VehicleConfig(k + 1, tuple(start[k]), seed=3, slot_rate=RATE) for k in range(n)],
        hub.port,
    )
    events = Events()
    settings = {"slot_rate": RATE, "wait_s": 30.0, "altitude": LOW_ALTITUDE_M} | config
    station = Station(hub, StationConfig(n, **settings), events)
    outcome: dict = {}

    def run() -> None:
        try:
            outcome["results"] = station.run(Scenario("ops", n, 6000.0, tuple(steps)))
        except Exception as exc:  # the test reads it
            outcome["error"] = exc

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    outcome["thread"] = thread
    return vehicles, station, events, outcome


def phases_started(events: Events) -> list[str]:
    return [e["name"] for e in events.of(EventKind.PHASE_STARTED)]


def answers(reply: dict) -> dict[str, str]:
    return {name: answer["result"] for name, answer in reply["results"].items()}


def test_held_they_stay_put_resumed_they_go_on_converted_they_fly_the_new_formation(fleet, hub):
    vehicles, station, events, outcome = flying_station(
        fleet, hub, 4, [Step("line", Mode.CENTER)], wait_for_operator=True, groups={"a": (1, 2)}
    )
    call = station.operator.call
    until(lambda: station.members or None)
    tracked = station.swarm.vehicles.values()  # at the altitude by its next GLOBAL_POSITION_INT
    until(lambda: all(abs(v.altitude - LOW_ALTITUDE_M) < 0.001 for v in tracked) or None)
    status = call({"command": "status"}, "test")
    assert [v["vehicle"] for v in status["vehicles"]] == ["1", "2", "3", "4"]
    assert all(v["flight"] == "in air" and v["frames_lost"] == 0 for v in status["vehicles"])
    table = status_table(status["vehicles"])
    assert table[0].split() == ["vehicle", "kind", "mode", "armed", "flight", "x", "y", "alt",
                                "batt", "phase", "heard", "lost", "state"]  # fmt: skip
    assert re.search(r" yes +in air ", table[1]) and table[1].split()[-2:] == ["0", "member"]
    assert phases_started(events) == []  # waits for the operator
    assert call({"command": "start"}, "test")["scenario"] == "flying"
    until(lambda: phases_started(events) or None)
    until(
        lambda: (
            all(np.any(v.position != s) for v, s in zip(vehicles, starts(4, 3), strict=True))
            or None
        )
    )

    held = call({"command": "hold", "vehicles": "a"}, "test")
    assert held["ok"] and answers(held) == {"1": "accepted", "2": "accepted"}
    assert vehicles[0].paused and vehicles[1].paused and not vehicles[2].paused
    at = [v.position.copy() for v in vehicles[:2]]
    until(lambda: all(v.slot > 10 for v in vehicles) or None)
    marks = [v.slot for v in vehicles]
    until(lambda: all(v.slot >= m + 5 for v, m in zip(vehicles, marks, strict=True)) or None)
    assert all(np.array_equal(v.position, p) for v, p in zip(vehicles[:2], at, strict=True))
    assert station.swarm.vehicles[1].state.flags & StateFlag.PAUSED

    assert call({"command": "resume"}, "test")["ok"]
    converted = call({"command": "convert", "shape": "circle"}, "test")
    assert converted["ok"], converted
    until(lambda: "circle (center)" in phases_started(events) or None)
    assert not vehicles[0].paused
    outcome["thread"].join(timeout=120)
    names = [r.report.name for r in outcome["results"]]
    assert names[-1] == "circle (center)" and outcome["results"][-1].report.reached
    assert outcome["results"][0].interrupted and names[0] == "line (center)"
    sent = events.of(EventKind.COMMAND_RECEIVED)
    commands = ["status", "start", "hold", "resume", "convert"]
    assert [e["request"]["command"] for e in sent] == commands
    told = events.of(EventKind.COMMAND_ANSWERED)
    assert told[2] == {
        "sender": "test",
        "command": "hold",
        "ok": True,
        "results": {"1": {"result": "accepted"}, "2": {"result": "accepted"}},
        "error": None,
    }


def test_landed_vehicles_leave_the_others_replan_then_return_home_and_land(fleet, hub):
    steps = [Step("line", Mode.CENTER), Step("circle", Mode.CENTER)]
    vehicles, station, events, outcome = flying_station(fleet, hub, 5, steps)
    call = station.operator.call
    until(lambda: phases_started(events) or None)
    landed = call({"command": "land", "vehicles": [2]}, "test")
    assert landed["ok"] and answers(landed) == {"2": "accepted"}
    until(lambda: not vehicles[1].armed or None)
    until(lambda: events.of(EventKind.REPLANNED) or None)
    assert events.of(EventKind.REPLANNED)[0]["left"] == [2]
    assert call({"command": "hold", "vehicles": [2]}, "test")["results"]["2"] == {
        "result": "refused",
        "reason": "left out: landed by the operator",
    }
    homes = {k + 1: tuple(s) for k, s in enumerate(starts(5, 3))}
    until(lambda: len(events.of(EventKind.PHASE_STARTED)) >= 2 or None)
    assert call({"command": "return"}, "test")["ok"]
    outcome["thread"].join(timeout=120)
    last = outcome["results"][-1]
    assert last.report.name == "return home" and last.report.reached and last.vehicles == 4
    assert all(r.report.collisions == 0 for r in outcome["results"])
    ring = station.config.sim.rule.ring_width
    for vehicle in vehicles:
        if vehicle.sysid != 2:  # the others at their homes (where they really are), landed
            assert np.hypot(*(vehicle.position - homes[vehicle.sysid])) <= ring
    assert not any(v.armed for v in vehicles)
    (down,) = events.of(EventKind.LANDED)
    assert sorted(down["landed"]) == [1, 3, 4, 5] and down["not_landed"] == []


def test_a_landed_vehicle_takes_off_again_and_rejoins_the_formation(fleet, hub):
    steps = [Step(shape, Mode.CENTER) for shape in ("line", "circle", "line", "circle")]
    vehicles, station, events, outcome = flying_station(fleet, hub, 5, steps)
    call = station.operator.call
    until(lambda: phases_started(events) or None)
    assert call({"command": "land", "vehicles": [2]}, "test")["ok"]
    assert call({"command": "kill", "vehicles": [3], "confirm": True}, "test")["ok"]
    until(lambda: events.of(EventKind.REPLANNED) or None)
    until(lambda: not vehicles[1].armed or None)  # it descends
    assert vehicles[1].goal is None  # down, and nothing to fly to
    again = call({"command": "takeoff"}, "test")  # all: those flying, and those landed
    assert again["ok"] and answers(again) == dict.fromkeys(["1", "2", "4", "5"], "accepted")
    assert vehicles[1].armed
    stopped = call({"command": "takeoff", "vehicles": [3]}, "test")["results"]["3"]
    assert stopped == {"result": "refused", "reason": "left out: motors stopped by the operator"}
    until(lambda: len(events.of(EventKind.REPLANNED)) >= 2 or None)
    first, second = events.of(EventKind.REPLANNED)[:2]
    assert sorted(first["left"]) == [2, 3] and first["vehicles"] == 3
    assert second["admitted"] == [2] and second["vehicles"] == 4
    outcome["thread"].join(timeout=120)
    last = outcome["results"][-1]
    assert last.report.name == "circle (center)" and last.report.reached and last.vehicles == 4
    assert all(r.report.collisions == 0 for r in outcome["results"])


def test_bad_requests_are_refused_and_a_flood_does_not_stop_the_station(fleet, hub):
    vehicles, station, events, outcome = flying_station(fleet, hub, 3, [Step("line")])
    call = station.operator.call
    until(lambda: phases_started(events) or None)
    assert "no group 'west'" in call({"command": "hold", "vehicles": "west"}, "test")["error"]
    refused = call({"command": "convert", "shape": "line", "vehicles": [1]}, "test")
    assert not refused["ok"] and "moves the whole swarm" in refused["results"]["1"]["reason"]
    assert call({"command": "hold", "vehicles": [9]}, "test")["results"] == {
        "9": {"result": "refused", "reason": "no such vehicle"}
    }
    unknown = call({"command": "convert", "shape": "hexagon"}, "test")
    assert not unknown["ok"] and "hexagon" in unknown["results"]["1"]["reason"]
    endpoint = ControlEndpoint("127.0.0.1", 0)
    endpoint.start(call)
    try:
        host, port = endpoint.address
        with socket.create_connection((host, port), timeout=10) as raw:
            lines = raw.makefile("rb")
            raw.sendall(b"{not json\n")
            assert "not a JSON request" in json.loads(lines.readline())["error"]
            raw.sendall(b'{"command": "status"}\n')
            assert json.loads(lines.readline())["ok"]
            raw.sendall(b"x" * (MAX_LINE_BYTES + 10) + b"\n")
            assert "longer than" in json.loads(lines.readline())["error"]

        def flood(_: int) -> str:
            try:
                with Control(f"{host}:{port}") as control:
                    return "ok" if control.status().ok else "refused"
            except ControlError as exc:
                return str(exc).split(":")[0]

        with ThreadPoolExecutor(max_workers=40) as pool:
            replies = list(pool.map(flood, range(200)))
        assert replies.count("ok") > 0 and set(replies) <= {"ok", "busy"}
    finally:
        endpoint.close()
    outcome["thread"].join(timeout=120)
    assert "error" not in outcome and outcome["results"][-1].report.reached
    assert "run is over" in call({"command": "status"}, "test")["error"]


def test_the_async_client_awaits_the_same_commands(fleet, hub):
    vehicles, station, events, outcome = flying_station(fleet, hub, 3, [Step("line")])
    until(lambda: phases_started(events) or None)
    endpoint = ControlEndpoint("127.0.0.1", 0)
    endpoint.start(station.operator.call)

    async def operate() -> tuple:
        host, port = endpoint.address
        async with AsyncControl(f"{host}:{port}") as control:
            held, status = await asyncio.gather(control.hold([2]), control.status())
            paused = vehicles[1].paused
            with pytest.raises(ControlError, match="no group 'west'"):
                await control.resume("west")
            resumed = await control.resume([2])
        with pytest.raises(ControlError, match="no station answered"):
            await AsyncControl(f"{host}:1").status()
        return held, status, paused, resumed

    try:
        held, status, paused, resumed = asyncio.run(operate())
    finally:
        endpoint.close()
    assert held.ok and held.answers == {"2": {"result": "accepted"}} and paused
    assert [v["vehicle"] for v in status.data["vehicles"]] == ["1", "2", "3"]
    assert resumed.ok and not vehicles[1].paused
    outcome["thread"].join(timeout=120)
    assert outcome["results"][-1].report.reached


# -- a scenario of commands -----------------------------------------------------------------------


def test_a_scenario_file_takes_commands_and_waits_and_is_checked_whole(tmp_path):
    path = tmp_path / "ops.json"
    steps = [{"formation": "line"}, {"command": "hold", "vehicles": [1]}, {"wait": 2.5}]
    path.write_text(json.dumps({"vehicles": 4, "steps": steps}))
    scenario = load_scenario(path)
    assert scenario.steps[1:] == (Command(steps[1]), Wait(2.5))
    assert scenario.conversions == (Step("line"),)
    check_commands(scenario)
    bad = dataclasses.replace(scenario, steps=(Step("line"), Command({"command": "fly"})))
    with pytest.raises(InputError, match="step 2: unknown command 'fly'"):
        check_commands(bad)
    for wrong, message in (
        ([{"formation": "line"}, {"wait": -1}], "a wait is"),
        ([{"wait": 3}], "at least one formation step"),
        ([{"formation": "line"}, {"hold": 1}], "a 'formation', a 'command' or a 'wait'"),
    ):
        path.write_text(json.dumps({"vehicles": 4, "steps": wrong}))
        with pytest.raises(InputError, match=message):
            load_scenario(path)


def test_the_scenario_gives_commands_the_way_the_operator_does(fleet, hub):
    steps = [
        Step("line", Mode.CENTER),
        Command({"command": "hold", "vehicles": [1, 2]}),
        Wait(1.0),
        Command({"command": "resume"}),
        Command({"command": "return"}),
    ]
    vehicles, station, events, outcome = flying_station(fleet, hub, 4, steps)
    outcome["thread"].join(timeout=120)
    assert [r.report.name for r in outcome["results"]] == ["line (center)", "return home"]
    assert all(r.report.reached for r in outcome["results"])
    given = [(e["sender"], e["request"]["command"]) for e in events.of(EventKind.COMMAND_RECEIVED)]
    assert given == [("scenario", "hold"), ("scenario", "resume"), ("scenario", "return")]
    told = {(e["command"], e["ok"]) for e in events.of(EventKind.COMMAND_ANSWERED)}
    assert told == {("hold", True), ("resume", True), ("return", True)}
    held = [e for e in events.events if e[1] == EventKind.COMMAND_RECEIVED][:2]
    assert held[1][0] - held[0][0] >= 1.0  # the wait between hold and resume
    assert not any(v.armed for v in vehicles)
