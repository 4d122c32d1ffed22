"""The follower rule hosted by the station for stock autopilots: kind detection, the arming and
mode handshake, and whole stations flying PlainVehicles (and Vehicles) served by threads over
loopback Links."""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import Counter

import numpy as np
from harness import Events, from_system

from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.planning.modes import Mode
from gcs.planning.orders import on_the_wire
from gcs.planning.scenario import PAPER, Scenario, Step
from gcs.station import Station, StationConfig
from gcs.station.observer import EventKind, NullObserver
from gcs.station.pilots import recognise
from gcs.station.pilots.ardupilot import ArduPilot
from gcs.station.pilots.handshake import READY_TIMEOUT_S, Handshake
from gcs.station.pilots.hosted import KIND_WAIT_S
from gcs.station.pilots.px4 import Px4
from gcs.station.swarm import OWN_RULE, Swarm
from protocol.geodetic import DEFAULT_ORIGIN, DEGREES_E7, to_geodetic
from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect
from protocol.messages import heartbeat
from vehicle_sim.autopilot import PlainConfig, PlainVehicle
from vehicle_sim.firmware import ARDUPILOT, PX4_HOLD, PX4_OFFBOARD
from vehicle_sim.paper import random_start
from vehicle_sim.params import RuleParams
from vehicle_sim.process import open_link, serve
from vehicle_sim.vehicle import Vehicle, VehicleConfig

ALTITUDE_M = 2.0
"""A low flight altitude: plain vehicles climb and land at the rates measured of the real ones,
and 10 m would add half a minute to every flight here."""
ACCEPTED, DENIED = dialect.MAV_RESULT_ACCEPTED, dialect.MAV_RESULT_DENIED
ARM, SET_MODE = dialect.MAV_CMD_COMPONENT_ARM_DISARM, dialect.MAV_CMD_DO_SET_MODE


def autopilot_heartbeat(sysid: int, autopilot: int):
    msg = heartbeat(dialect.MAV_TYPE_QUADROTOR, autopilot=autopilot)
    return from_system(msg, sysid)


def local_position(sysid: int, x: float, y: float):
    msg = dialect.MAVLink_local_position_ned_message(0, x, y, 0, 0, 0, 0)
    return from_system(msg, sysid)


def global_position(sysid: int, x: float, y: float, lat_lon: tuple[int, int] | None = None):
    lat, lon, _ = to_geodetic(DEFAULT_ORIGIN, np.array(x), np.array(y), np.array(0.0))
    lat_lon = lat_lon or (round(float(lat) * DEGREES_E7), round(float(lon) * DEGREES_E7))
    msg = dialect.MAVLink_global_position_int_message(0, *lat_lon, 0, 0, 0, 0, 0, 0)
    return from_system(msg, sysid)


def ack(command: int, result: int):
    return dialect.MAVLink_command_ack_message(command, result, 0, 0, 255, 190)


# -- kinds ------------------------------------------------------------------------------------


def test_a_px4_or_ardupilot_heartbeat_without_a_state_is_a_stock_autopilot_after_the_wait():
    swarm = Swarm()
    swarm.heard(autopilot_heartbeat(1, dialect.MAV_AUTOPILOT_PX4), 0.0)
    swarm.heard(autopilot_heartbeat(2, dialect.MAV_AUTOPILOT_ARDUPILOTMEGA), 0.0)
    swarm.heard(autopilot_heartbeat(3, dialect.MAV_AUTOPILOT_GENERIC), 0.0)
    for sysid in (1, 2, 3):
        swarm.heard(global_position(sysid, 10.0, 20.0), 0.0)
    assert recognise(swarm, KIND_WAIT_S - 0.1) == []
    decided = recognise(swarm, KIND_WAIT_S)
    assert [(v.sysid, v.kind) for v in decided] == [
        (1, Px4.kind),
        (2, ArduPilot.kind),
    ]
    assert swarm.vehicles[3].kind is None  # no stock autopilot: it waits for its state
    assert recognise(swarm, KIND_WAIT_S + 1) == []  # each decided once


def test_a_state_makes_a_vehicle_own_rule_whatever_its_autopilot():
    swarm = Swarm()
    swarm.heard(autopilot_heartbeat(1, dialect.MAV_AUTOPILOT_PX4), 0.0)
    swarm.heard(global_position(1, 1.0, 2.0), 0.0)
    state = dialect.MAVLink_formation_state_message(0, 0, 1.0, 2.0, 1.0, 2.0, 0)
    swarm.heard(from_system(state, 1), 0.5)
    assert recognise(swarm, KIND_WAIT_S) == []
    assert swarm.vehicles[1].kind == OWN_RULE


def test_a_stock_autopilot_is_placed_by_global_position_int_alone():
    """A real PX4's LOCAL_POSITION_NED is around its own EKF origin (measured: three PX4s 15 m
    apart read a few metres from (0, 0)); ArduCopter's GLOBAL_POSITION_INT reads 0, 0 until its
    EKF has an origin (measured)."""
    swarm = Swarm()
    swarm.heard(autopilot_heartbeat(1, dialect.MAV_AUTOPILOT_PX4), 0.0)
    swarm.heard(local_position(1, 0.1, -3.5), 0.0)
    swarm.heard(global_position(1, 0.0, 0.0, lat_lon=(0, 0)), 0.0)
    assert recognise(swarm, KIND_WAIT_S) == []  # no position yet
    swarm.heard(global_position(1, 120.0, -80.0), 1.0)
    (vehicle,) = recognise(swarm, KIND_WAIT_S)
    assert np.allclose(vehicle.geodetic, (120.0, -80.0), atol=0.02)  # 1e-7 degrees: 1.1 cm
    assert np.allclose(vehicle.placed, (120.0, -80.0), atol=0.02)


# -- arming and the setpoint mode -------------------------------------------------------------


def handshake_of(kind, now: float = 0.0, timeout_s: float = READY_TIMEOUT_S) -> Handshake:
    return Handshake(kind.mode, kind.steps(10.0), 10.0, timeout_s, now)


def test_the_handshake_sets_px4_offboard_then_arms_and_retries_until_acknowledged():
    handshake = handshake_of(Px4)
    mode = handshake.due(1, 0.0)
    assert (mode.command, mode.param1, mode.param2, mode.param3) == (SET_MODE, 1.0, 6.0, 0.0)
    assert handshake.due(1, 0.5) is None
    assert handshake.due(1, 1.0).command == SET_MODE  # no answer: again
    handshake.acknowledged(ack(SET_MODE, ACCEPTED), 1.2)
    arm = handshake.due(1, 1.2)
    assert (arm.command, arm.param1) == (ARM, 1.0)
    handshake.acknowledged(ack(ARM, dialect.MAV_RESULT_TEMPORARILY_REJECTED), 1.3)
    assert not handshake.done and handshake.failure is None
    assert handshake.waiting == "arming: MAV_RESULT_TEMPORARILY_REJECTED"
    assert handshake.due(1, 1.9).command == ARM  # rejected for now: tried again
    handshake.acknowledged(ack(ARM, ACCEPTED), 2.0)
    assert not handshake.done and handshake.waiting == "the climb to 10 m"
    handshake.climbed(7.9, 2.5)
    assert not handshake.done
    handshake.climbed(8.1, 2.6)
    assert handshake.done and handshake.due(1, 3.0) is None


def test_ardupilot_refuses_arming_while_it_boots_and_is_asked_again_saying_why():
    """Measured: ArduCopter answers FAILED for about 41 s, with an "Arm: ..." STATUSTEXT."""
    handshake = handshake_of(ArduPilot)
    handshake.acknowledged(ack(SET_MODE, ACCEPTED), 0.1)
    for t in range(1, 40):
        assert handshake.due(1, float(t)).command == ARM
        handshake.acknowledged(
            ack(ARM, dialect.MAV_RESULT_FAILED), t + 0.1, "Arm: Need Position Estimate"
        )
    assert handshake.failure is None
    assert handshake.waiting == "arming: Arm: Need Position Estimate"
    handshake.acknowledged(ack(ARM, ACCEPTED), 41.5)
    takeoff = handshake.due(1, 41.5)
    assert (takeoff.command, takeoff.param7) == (dialect.MAV_CMD_NAV_TAKEOFF, 10.0)


def test_the_handshake_asks_again_for_the_mode_a_heartbeat_since_shows_it_left():
    handshake = handshake_of(Px4)
    handshake.acknowledged(ack(SET_MODE, ACCEPTED), 0.0)
    handshake.acknowledged(ack(ARM, ACCEPTED), 1.0)
    handshake.climbed(10.0, 1.2)
    handshake.heartbeat(PX4_HOLD, True, 0.9, 1.1)  # sent before the switch
    handshake.heartbeat(PX4_OFFBOARD, True, 1.5, 1.5)
    assert handshake.done
    handshake.heartbeat(PX4_HOLD, True, 300.0, 300.0)  # it fell back to HOLD, long after
    assert not handshake.done and handshake.due(1, 300.0).command == SET_MODE
    handshake.acknowledged(ack(SET_MODE, ACCEPTED), 300.1)
    assert handshake.done


def test_the_handshake_sets_ardupilot_guided_arms_and_takes_off():
    handshake = handshake_of(ArduPilot)
    assert handshake.due(1, 0.0).param2 == 4.0
    handshake.acknowledged(ack(SET_MODE, ACCEPTED), 0.1)
    assert handshake.due(1, 0.1).command == ARM


def test_a_refusal_for_good_or_silence_ends_the_handshake_with_a_sentence():
    refused = handshake_of(Px4)
    refused.acknowledged(ack(SET_MODE, DENIED), 0.1)
    assert refused.failure == "the setpoint mode refused (MAV_RESULT_DENIED)" and not refused.done
    silent = handshake_of(Px4, timeout_s=30.0)
    silent.acknowledged(ack(SET_MODE, ACCEPTED), 0.0)
    assert silent.due(1, 30.0) is not None
    assert silent.due(1, 30.1) is None
    assert silent.failure == "not ready within 30 s: waiting for arming"


def test_landing_sends_nav_land_until_accepted_and_asks_no_mode_back():
    handshake = handshake_of(Px4)
    handshake.acknowledged(ack(SET_MODE, ACCEPTED), 0.0)
    handshake.acknowledged(ack(ARM, ACCEPTED), 0.5)
    handshake.climbed(10.0, 1.2)
    handshake.land(60.0)
    assert handshake.due(1, 60.0).command == dialect.MAV_CMD_NAV_LAND
    handshake.acknowledged(ack(dialect.MAV_CMD_NAV_LAND, ACCEPTED), 60.2)
    handshake.heartbeat(PX4_HOLD, True, 61.0, 61.0)
    assert handshake.due(1, 62.0) is None and handshake.failure is None
    assert handshake.due(1, 60.0 + READY_TIMEOUT_S + 0.1) is None  # still armed: given up
    assert handshake.failure == f"not landed within {READY_TIMEOUT_S:g} s: waiting for touch-down"


# -- stations flying stock autopilots -----------------------------------------------------------


def float32_start(n: int, seed: int) -> np.ndarray:
    """A seeded start that LOCAL_POSITION_NED carries exactly (float32 values)."""
    return on_the_wire(random_start(n, seed))


def plain(sysid: int, start, **options) -> PlainConfig:
    # U_max x slot rate must not exceed the speed limit (docs/processes.md, "Vehicle kinds").
    return PlainConfig(
        sysid, tuple(start), telemetry_rate=50.0, max_speed=200.0, boot_s=0.0, **options
    )


def test_plain_vehicles_alone_in_lockstep_end_where_the_batch_simulator_ends(fleet, hub):
    n, seed, rule = 4, 4, RuleParams(sigma=1.5, u_max=4.5)
    start = float32_start(n, seed)
    configs = [plain(k + 1, start[k]) for k in range(n)]
    configs[1] = dataclasses.replace(configs[1], firmware=ARDUPILOT)
    vehicles = fleet(configs, hub.port)
    scenario = dataclasses.replace(PAPER, vehicles=n)
    config = StationConfig(
        n, altitude=ALTITUDE_M, sim=SimParams(rule), lockstep=True, wait_s=30.0, seed=seed
    )
    events = Events()
    station = Station(hub, config, events)
    results = station.run(scenario)
    modes = [(v.mode, v.armed) for v in vehicles]
    runs = simulate_scenario(start, scenario, SimParams(rule), seed)
    assert [r.report.slots for r in results] == [run.report.slots for run in runs]
    assert all(r.report.reached and r.report.collisions == 0 for r in results)
    models = np.array([station.pilots.of(k + 1).vehicles[k + 1].model.position for k in range(n)])
    assert np.abs(models - runs[-1].trajectory[-1]).max() <= 1e-9
    flown = np.array([v.position for v in vehicles])  # where the autopilots flew: the setpoints,
    assert np.abs(flown - runs[-1].trajectory[-1]).max() < 0.0056  # to 1e-7 degrees (1.1 cm)
    kinds = {e["vehicle"]: e["kind"] for e in events.of(EventKind.VEHICLE_KIND)}
    assert kinds == {1: "px4", 2: "ardupilot", 3: "px4", 4: "px4"}
    assert modes == [("LAND", False)] * 4  # landed where they ended, and disarmed


def test_a_mixed_swarm_in_real_time_flies_a_circle_and_a_line_without_collision(fleet, hub):
    n, seed, rate = 6, 3, 10.0
    start = random_start(n, seed)
    own = [VehicleConfig(k + 1, tuple(start[k]), seed=seed, slot_rate=rate) for k in (0, 2, 4)]
    stock = [plain(k + 1, start[k]) for k in (1, 3, 5)]
    fleet(own + stock, hub.port)
    steps = (Step("circle", Mode.CENTER), Step("line", Mode.LEADER, leader=0))
    scenario = Scenario("mixed", n, 6000.0, steps)
    config = StationConfig(n, altitude=ALTITUDE_M, slot_rate=rate, wait_s=30.0, seed=seed)
    station = Station(hub, config)
    results = station.run(scenario)
    assert all(r.report.reached and r.report.collisions == 0 for r in results)
    assert sorted(station.pilots.adopted) == [2, 4, 6]


class Unarmable(PlainVehicle):
    def _arm(self, arm: bool, now: float):
        return DENIED, []


class Mute(PlainVehicle):
    """Never answers DO_SET_MODE (its acknowledgements are lost)."""

    def _on_command(self, msg, now: float):
        return [] if msg.command == SET_MODE else super()._on_command(msg, now)


def serve_threads(
    vehicles, port: int, running: threading.Event, signing_key: bytes | None = None
) -> list[tuple[threading.Thread, Link]]:
    threads = []
    for vehicle in vehicles:
        link = open_link(vehicle.config, f"udpout:127.0.0.1:{port}", signing_key)
        thread = threading.Thread(target=serve, args=(vehicle, link, running.is_set))
        thread.start()
        threads.append((thread, link))
    return threads


def test_a_stock_autopilot_that_refuses_or_never_answers_is_left_out_and_the_rest_fly(fleet, hub):
    n, rate = 4, 10.0
    start = random_start(n, 6)
    fleet([VehicleConfig(k + 1, tuple(start[k]), slot_rate=rate) for k in (0, 1)], hub.port)
    now = time.monotonic()
    odd = [Unarmable(plain(3, start[2]), now), Mute(plain(4, start[3]), now)]
    running = threading.Event()
    running.set()
    threads = serve_threads(odd, hub.port, running)
    try:
        events = Events()
        ready_s = 5.0
        config = StationConfig(
            n,
            altitude=ALTITUDE_M,
            slot_rate=rate,
            wait_s=KIND_WAIT_S + ready_s + 3,
            ready_timeout_s=ready_s,
        )
        station = Station(hub, config, events)
        scenario = Scenario("line", n, 4000.0, (Step("line", Mode.CENTER),))
        (result,) = station.run(scenario)
    finally:
        running.clear()
        for thread, link in threads:
            thread.join(timeout=5)
            link.close()
    assert result.vehicles == 2 and result.report.reached
    assert station.roster.left_out == {
        3: "arming refused (MAV_RESULT_DENIED)",
        4: "not ready within 5 s: waiting for the setpoint mode",
    }
    assert [e["vehicle"] for e in events.of(EventKind.VEHICLE_REFUSED)] == [3, 4]


def test_a_mixed_swarm_in_lockstep_flies_the_paper_scenario_without_collision(fleet, hub):
    n, seed = 4, 5
    start = float32_start(n, seed)
    own = [VehicleConfig(k + 1, tuple(start[k]), seed=seed, lockstep=True) for k in (0, 2)]
    fleet(own + [plain(k + 1, start[k]) for k in (1, 3)], hub.port)
    scenario = dataclasses.replace(PAPER, vehicles=n)
    config = StationConfig(n, altitude=ALTITUDE_M, lockstep=True, wait_s=30.0, seed=seed)
    results = Station(hub, config).run(scenario)
    runs = simulate_scenario(start, scenario, SimParams(), seed)
    assert [r.report.name for r in results] == [run.report.name for run in runs]
    assert all(r.report.reached and r.report.collisions == 0 for r in results)


class HoldOnTakeOff(NullObserver):
    """When the first phase starts, the PX4 falls back to HOLD, as its watchdog does when the
    setpoint stream stops for COM_OF_LOSS_T."""

    def __init__(self, vehicle: PlainVehicle) -> None:
        self.vehicle = vehicle

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        if kind == EventKind.PHASE_STARTED and data["phase"] == 1:
            self.vehicle.custom_mode, self.vehicle.failsafe_active = PX4_HOLD, True


def test_a_px4_that_falls_back_to_hold_is_asked_for_offboard_again_and_flies_on(fleet, hub):
    n, rate = 3, 10.0
    start = random_start(n, 8)
    own = [VehicleConfig(k + 1, tuple(start[k]), slot_rate=rate) for k in (0, 1)]
    *_, px4 = fleet([*own, plain(3, start[2])], hub.port)
    config = StationConfig(n, altitude=ALTITUDE_M, slot_rate=rate, wait_s=30.0)
    scenario = Scenario("line", n, 4000.0, (Step("line", Mode.CENTER),))
    (result,) = Station(hub, config, HoldOnTakeOff(px4)).run(scenario)
    assert result.report.reached and result.report.collisions == 0
    assert px4.commands["MAV_CMD_DO_SET_MODE"] >= 2  # OFFBOARD again after the hold
    assert (px4.mode, px4.armed) == ("LAND", False)


def stop_threads(threads: list[tuple[threading.Thread, Link]], running: threading.Event) -> None:
    running.clear()
    for thread, link in threads:
        thread.join(timeout=5)
        link.close()


def test_with_signing_own_rule_followers_take_the_states_of_a_hosted_leader():
    key, n, rate = bytes(range(32)), 4, 10.0
    start = random_start(n, 2)
    now = time.monotonic()
    own = [Vehicle(VehicleConfig(k + 1, tuple(start[k]), slot_rate=rate), now) for k in (0, 2)]
    stock = [PlainVehicle(plain(k + 1, start[k]), now) for k in (1, 3)]
    heard: Counter[int] = Counter()

    def count(direction, time_s, peer, raw, msg) -> None:
        if msg is not None and msg.get_type() == "FORMATION_STATE":
            heard[msg.get_srcSystem()] += 1

    signed = {"source_system": GCS_SYSID, "source_component": GCS_COMPID, "signing_key": key}
    running = threading.Event()
    running.set()
    with Link("udpin:127.0.0.1:0", **signed) as hub:
        threads = serve_threads(own + stock, hub.port, running, key)
        for _, link in threads[:2]:
            link.on_frame = count
        try:
            scenario = Scenario("line", n, 4000.0, (Step("line", Mode.LEADER, leader=1),))
            config = StationConfig(n, altitude=ALTITUDE_M, slot_rate=rate, wait_s=30.0)
            (result,) = Station(hub, config).run(scenario)
        finally:
            stop_threads(threads, running)
    assert result.report.reached and result.report.collisions == 0
    assert heard[2] > 0 and heard[4] > 0  # the hosted vehicles' states reached them
    for _, link in threads[:2]:
        assert link.stats.unsigned == link.stats.bad_signature == link.stats.replayed == 0


class LoseAndReturn(NullObserver):
    """When the first phase starts, silences one hosted vehicle; once the station declares it
    lost, a new one of its system id (rebooted) starts where it was."""

    def __init__(self, gone: PlainVehicle, running: threading.Event, port: int) -> None:
        self.events = Events()
        self.gone, self.running, self.port = gone, running, port
        self.back: list[tuple[threading.Thread, Link]] = []
        self._back_running = threading.Event()

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        self.events.event(time_s, kind, data)
        if kind == EventKind.PHASE_STARTED:
            self.running.clear()
        elif (
            kind == EventKind.VEHICLE_LOST and data["vehicle"] == self.gone.sysid and not self.back
        ):
            again = PlainVehicle(plain(self.gone.sysid, self.gone.position), time.monotonic())
            self._back_running.set()
            self.back = serve_threads([again], self.port, self._back_running)

    def close(self) -> None:
        stop_threads(self.back, self._back_running)


def test_a_hosted_vehicle_lost_and_back_is_hosted_anew_and_admitted_again(fleet, hub):
    n, seed, rate = 4, 5, 10.0
    start = random_start(n, seed)
    fleet(
        [VehicleConfig(k + 1, tuple(start[k]), seed=seed, slot_rate=rate) for k in (0, 2)], hub.port
    )
    fleet([plain(2, start[1])], hub.port)
    gone = PlainVehicle(plain(4, start[3]), time.monotonic())
    running = threading.Event()
    running.set()
    threads = serve_threads([gone], hub.port, running)
    observer = LoseAndReturn(gone, running, hub.port)
    config = StationConfig(
        n, altitude=ALTITUDE_M, slot_rate=rate, wait_s=30.0, lost_after_s=1.0, admit_after_s=1.0
    )
    station = Station(hub, config, observer)
    try:
        steps = (
            Step("circle", Mode.CENTER),
            Step("line", Mode.CENTER),
            Step("circle", Mode.CENTER),
        )
        results = station.run(Scenario("three", n, 6000.0, steps))
    finally:
        stop_threads(threads, running)
        observer.close()
    events = observer.events
    assert [e["vehicle"] for e in events.of(EventKind.VEHICLE_ADMITTED)] == [4]
    # Both are recognised at the start, in the order their positions came; 4 again once back.
    kinds = [e["vehicle"] for e in events.of(EventKind.VEHICLE_KIND)]
    assert sorted(kinds[:2]) == [2, 4] and kinds[2:] == [4]
    assert results[-1].vehicles == n and results[-1].report.reached
    assert all(r.report.collisions == 0 for r in results)
    assert sorted(station.pilots.adopted) == [2, 4]
