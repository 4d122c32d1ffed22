"""Batteries: the pack model (seeded spread, drain per second armed and per metre), what our
vehicles report of it, their landing when it runs low, and a station flying on without a
vehicle whose battery ran low (vehicles served by threads over loopback Links)."""

from __future__ import annotations

import re
import threading

import numpy as np
import pytest
from harness import LOW_ALTITUDE_M, Events, from_system, until

from gcs.planning.modes import Mode
from gcs.planning.scenario import Scenario, Step
from gcs.station import Station, StationConfig
from gcs.station.observer import EventKind
from gcs.station.roster import Roster
from gcs.station.swarm import Swarm, Tracked
from protocol.errors import InputError
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from vehicle_sim.battery import Battery, BatteryParams, battery_for, drained
from vehicle_sim.fence import Fence
from vehicle_sim.vehicle import Vehicle, VehicleConfig

ARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM


def test_each_pack_is_its_seeds_and_vehicles_and_within_the_spread():
    params = BatteryParams(endurance_s=1000.0, range_m=10000.0, spread=0.1, start=0.9, seed=4)
    packs = [battery_for(params, k) for k in range(1, 51)]
    assert packs[0] == battery_for(params, 1) and packs[0] != battery_for(params, 2)
    assert packs[0] != battery_for(BatteryParams(spread=0.1, start=0.9, seed=5), 1)
    charges = np.array([p.charge for p in packs])
    assert ((charges >= 0.81) & (charges <= 0.99)).all() and charges.std() > 0.01
    endurance = np.array([1.0 / p.per_s for p in packs])
    assert ((endurance >= 900) & (endurance <= 1100)).all()
    assert battery_for(BatteryParams(spread=0.0), 7) == Battery(1.0, 1 / 1200, 1 / 20000)


def test_a_pack_drains_by_the_second_armed_and_the_metre_flown():
    pack = Battery(0.5, per_s=0.01, per_m=0.001)
    assert drained(pack, 10.0, 0.0).charge == pytest.approx(0.4)
    assert drained(pack, 10.0, 100.0).charge == pytest.approx(0.3)
    assert drained(pack, 100.0, 0.0).charge == 0.0
    assert (pack.percent, drained(pack, 0.0, 400.5).percent) == (50, 9)
    assert drained(pack, 0.0, 400.5).low and not drained(pack, 0.0, 390.0).low
    assert Battery(1.0, 0, 0).voltage_mv == 16800 and Battery(0.0, 0, 0).voltage_mv == 13200


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"endurance_s": 0.0}, "--battery-endurance must be > 0"),
        ({"range_m": float("nan")}, "--battery-range must be > 0"),
        ({"spread": 1.0}, "--battery-spread must be in"),
        ({"start": 0.0}, "start charge must be in"),
    ],
)
def test_nonsense_battery_parameters_are_refused(params, message):
    with pytest.raises(InputError, match=message):
        BatteryParams(**params)


def tell(vehicle: Vehicle, msg, now: float = 0.0) -> list:
    return vehicle.receive(from_system(msg, GCS_SYSID, GCS_COMPID), now)


def command(cmd: int, p1: float = 0.0):
    return dialect.MAVLink_command_long_message(1, VEHICLE_COMPID, cmd, 0, p1, 0, 0, 0, 0, 0, 0)


def test_our_vehicle_reports_its_battery_drains_it_and_lands_when_it_runs_low():
    pack = BatteryParams(endurance_s=10.0, range_m=1e9, spread=0.0, start=0.2)
    vehicle = Vehicle(VehicleConfig(sysid=1, start=(0.0, 0.0), battery=pack), 0.0)
    sent = {m.get_type(): m for m in vehicle.telemetry_messages(0.0)}
    assert sent["SYS_STATUS"].battery_remaining == 20
    asked = tell(
        vehicle, command(dialect.MAV_CMD_REQUEST_MESSAGE, dialect.MAVLINK_MSG_ID_BATTERY_STATUS)
    )
    status = next(m for m in asked if m.get_type() == "BATTERY_STATUS")
    assert status.battery_remaining == 20 and status.current_consumed == 4000
    tell(vehicle, command(ARM, 1.0))
    slots = 0
    while not vehicle.battery.low:
        assert vehicle.watchdog(slots * vehicle.slot_period) == []
        vehicle.decide(slots * vehicle.slot_period)
        slots += 1
    assert slots in (6, 7)  # about a second armed: 10% of the charge
    left = vehicle.battery.percent
    said = vehicle.watchdog(1.2)
    assert left < 10 and [m.text for m in said if m.get_type() == "STATUSTEXT"] == [
        f"battery {left}%: landing"
    ]
    assert not vehicle.armed and vehicle.sys_status(1.2).battery_remaining == left
    (ack, refusal) = tell(vehicle, command(ARM, 1.0), 1.3)
    assert ack.result == dialect.MAV_RESULT_DENIED
    assert refusal.text == f"command refused: battery {left}%: too low to arm"


def test_a_station_flies_on_without_a_vehicle_whose_battery_ran_low(fleet, hub):
    starts = np.array([[-30.0, -30.0], [30.0, -30.0], [30.0, 30.0], [-30.0, 30.0], [0.0, 0.0]])
    low = BatteryParams(endurance_s=16.0, spread=0.0, start=0.35)  # 10% left 4 s after arming
    configs = [
        VehicleConfig(
            k + 1, tuple(starts[k]), slot_rate=20.0, **({"battery": low} if k == 4 else {})
        )
        for k in range(5)
    ]
    vehicles = fleet(configs, hub.port)
    events = Events()
    config = StationConfig(
        5, slot_rate=20.0, wait_s=30.0, battery_return=10.0, altitude=LOW_ALTITUDE_M
    )  # no return: it lands where it is
    station = Station(hub, config, events)
    steps = tuple(Step(shape, Mode.CENTER) for shape in ("line", "circle") * 4)
    outcome: dict = {}
    thread = threading.Thread(
        target=lambda: outcome.update(r=station.run(Scenario("battery", 5, 8000.0, steps)))
    )
    thread.start()
    until(lambda: events.of(EventKind.REPLANNED) or None, timeout=60)
    (replanned,) = events.of(EventKind.REPLANNED)[:1]
    assert replanned["left"] == [5] and replanned["vehicles"] == 4
    until(lambda: not vehicles[4].armed or None)  # it descends
    status = station.operator.call({"command": "status", "vehicles": [1, 5]}, "test")
    first, fifth = status["vehicles"]
    assert re.fullmatch(r"battery \d%: landed", fifth["left_out"]) and fifth["battery"] < 10
    assert not fifth["armed"] and first["battery"] >= 90
    thread.join(timeout=120)
    assert outcome["r"][-1].report.reached and outcome["r"][-1].vehicles == 4
    assert all(r.report.collisions == 0 for r in outcome["r"]) and not vehicles[4].armed


def test_a_vehicle_that_fails_its_pre_flight_check_is_left_out_and_the_rest_fly(fleet, hub):
    starts = [(-30.0, -30.0), (30.0, -30.0), (30.0, 30.0), (-30.0, 30.0)]
    weak = BatteryParams(spread=0.0, start=0.15)
    configs = [
        VehicleConfig(k + 1, starts[k], slot_rate=20.0, **({"battery": weak} if k == 3 else {}))
        for k in range(4)
    ]
    vehicles = fleet(configs, hub.port)
    events = Events()
    station = Station(hub, StationConfig(4, slot_rate=20.0, wait_s=30.0), events)
    (result,) = station.run(Scenario("preflight", 4, 8000.0, (Step("line", Mode.CENTER),)))
    assert result.report.reached and result.vehicles == 3 and station.members == [1, 2, 3]
    (refused,) = events.of(EventKind.VEHICLE_REFUSED)
    assert refused["vehicle"] == 4
    assert re.fullmatch(r"pre-flight: battery 1[45]%, below 30%", refused["reason"])
    until(lambda: not vehicles[3].armed or None)


def test_the_pre_flight_checks_name_the_first_problem_of_each_vehicle():
    fence = Fence.rectangle((-50.0, -50.0), (50.0, 50.0))
    config = StationConfig(4, fence=fence)
    roster = Roster(config, Swarm(), None, lambda event: None, lambda: 10.0, lambda: 0.1)

    def vehicle(beat_s: float, battery: int | None, at: tuple[float, float]) -> Tracked:
        tracked = Tracked(1, 10.0, 0.0, beat_s=beat_s, battery=battery)
        tracked.state = dialect.MAVLink_formation_state_message(0, 0, *at, *at, 0, 0)
        return tracked

    assert roster.preflight_problem(vehicle(9.5, 80, (0.0, 0.0)), 10.0) is None
    assert roster.preflight_problem(vehicle(9.5, None, (0.0, 0.0)), 10.0) is None  # not told
    assert roster.preflight_problem(vehicle(0.5, 80, (0.0, 0.0)), 10.0) is None  # 9.5 s ago
    silent = roster.preflight_problem(vehicle(-0.5, 80, (0.0, 0.0)), 10.0)
    assert silent == "pre-flight: no heartbeat for 10.5 s"
    weak = roster.preflight_problem(vehicle(9.5, 29, (0.0, 0.0)), 10.0)
    assert weak == "pre-flight: battery 29%, below 30%"
    outside = roster.preflight_problem(vehicle(9.5, 80, (60.0, 0.0)), 10.0)
    assert outside == "pre-flight: at (60.0, 0.0), outside the fence"
