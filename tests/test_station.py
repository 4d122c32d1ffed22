"""The ground station in-process: its bookkeeping of each vehicle (`Swarm`), the orders as
MAVLink, and a whole station flying vehicles served by threads over loopback Links."""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np
import pytest
from harness import from_system

from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.planning import formations
from gcs.planning.modes import Mode, PhaseKind
from gcs.planning.orders import orders_for
from gcs.planning.plan import form_phase
from gcs.planning.scenario import PAPER, Scenario, Step
from gcs.station import Station, StationConfig, StationError
from gcs.station.membership import LossPolicy
from gcs.station.messages import acknowledged, order_messages
from gcs.station.observer import EventKind, NullObserver
from gcs.station.swarm import Heard, Swarm
from protocol.mavlink import StateFlag, dialect
from protocol.messages import heartbeat, position_target
from vehicle_sim.paper import random_start
from vehicle_sim.params import RuleParams
from vehicle_sim.vehicle import VehicleConfig

ARMED = dialect.MAV_MODE_FLAG_SAFETY_ARMED


def vehicle_heartbeat(sysid: int, armed: bool = False, seq: int = 0):
    msg = heartbeat(dialect.MAV_TYPE_QUADROTOR, base_mode=ARMED if armed else 0)
    return from_system(msg, sysid, seq=seq)


def state(sysid: int, slot: int = 0, x: float = 1.0, y: float = 2.0, flags: int = 0, phase=0):
    msg = dialect.MAVLink_formation_state_message(slot, phase, x, y, x, y, flags)
    return from_system(msg, sysid)


# -- what the station knows of each vehicle ---------------------------------------------------


def test_a_vehicle_is_found_by_its_first_heartbeat_and_armed_by_its_heartbeats():
    swarm = Swarm()
    assert swarm.heard(vehicle_heartbeat(3), 0.0)[0] == "found"
    news, vehicle = swarm.heard(vehicle_heartbeat(3, armed=True, seq=1), 0.1)
    assert news is None and vehicle.armed
    swarm.heard(vehicle_heartbeat(3, armed=False, seq=2), 0.2)
    assert not swarm.vehicles[3].armed


def test_a_gcs_heartbeat_or_a_state_from_an_unknown_system_finds_nobody():
    swarm = Swarm()
    assert swarm.heard(from_system(heartbeat(dialect.MAV_TYPE_GCS), 4), 0.0) == (None, None)
    assert swarm.heard(state(5), 0.0) == (Heard.UNKNOWN, None)
    assert swarm.vehicles == {}


def test_a_non_finite_state_is_refused_and_the_last_good_one_kept():
    swarm = Swarm()
    swarm.heard(vehicle_heartbeat(2), 0.0)
    swarm.heard(state(2, x=5.0, y=6.0), 0.1)
    news, _ = swarm.heard(state(2, x=math.nan), 0.2)
    assert news == Heard.NOT_FINITE
    assert swarm.vehicles[2].position == (5.0, 6.0)


def test_a_silent_vehicle_is_lost_once_and_found_again_when_heard():
    swarm = Swarm()
    swarm.heard(vehicle_heartbeat(1), 0.0)
    swarm.heard(vehicle_heartbeat(2), 4.0)
    assert [v.sysid for v in swarm.newly_lost(5.5, after_s=5.0)] == [1]
    assert swarm.newly_lost(6.0, after_s=5.0) == []
    assert swarm.present() == [2]
    assert swarm.heard(vehicle_heartbeat(1, seq=1), 7.0)[0] == "found"
    assert swarm.present() == [1, 2]


def test_frames_missing_from_the_sequence_numbers_are_counted_across_the_wrap():
    swarm = Swarm()
    for seq in (250, 251, 254, 255, 3):
        swarm.heard(vehicle_heartbeat(1, seq=seq), 0.0)
    assert swarm.vehicles[1].missing_frames == 2 + 3


def test_decided_and_settled_ignore_a_pending_state():
    swarm = Swarm()
    swarm.heard(vehicle_heartbeat(1), 0.0)
    swarm.heard(state(1, slot=4, flags=StateFlag.PENDING | StateFlag.SETTLED), 0.0)
    vehicle = swarm.vehicles[1]
    assert not vehicle.decided(4) and not vehicle.settled()
    swarm.heard(state(1, slot=4, flags=StateFlag.SETTLED), 0.0)
    assert vehicle.decided(4) and not vehicle.decided(5) and vehicle.settled()


# -- the orders as MAVLink ----------------------------------------------------------------------


def test_leader_orders_name_references_by_system_id_and_center_orders_are_setpoints():
    start = random_start(6, 1)
    formation = formations.circle(6, 5000.0)
    sysids = [11, 12, 13, 14, 15, 16]
    leader = form_phase(start, formation, PhaseKind.LEADER)
    follow = order_messages(leader, orders_for(leader, formation, start), sysids, number=3)
    assert {m.get_type() for m in follow} == {"FORMATION_FOLLOW"}
    assert [m.target_system for m in follow] == sysids
    assert {m.phase for m in follow} == {3}
    references = [m.reference_system for m in follow]
    assert references.count(0) == 1 and set(references) - {0} <= set(sysids)
    center = form_phase(start, formation, PhaseKind.CENTER)
    setpoints = order_messages(center, orders_for(center, formation, start), sysids, number=4)
    assert {m.get_type() for m in setpoints} == {"SET_POSITION_TARGET_LOCAL_NED"}
    assert np.allclose([(m.x, m.y) for m in setpoints], center.goals, atol=1e-4)


def test_an_order_counts_as_acknowledged_only_when_the_vehicle_pursues_it():
    swarm = Swarm()
    swarm.heard(vehicle_heartbeat(1), 0.0)
    vehicle = swarm.vehicles[1]
    follow = dialect.MAVLink_formation_follow_message(1, 1, 7, 2, 3.0, 4.0)
    setpoint = position_target(1, 10.0, 20.0)
    assert not acknowledged(vehicle, follow) and not acknowledged(vehicle, setpoint)
    swarm.heard(state(1, phase=7), 0.0)
    assert acknowledged(vehicle, follow)
    swarm.heard(state(1, flags=StateFlag.HAS_GOAL), 0.0)
    assert not acknowledged(vehicle, setpoint)  # a goal, but not this one confirmed
    echo = dialect.MAVLink_position_target_local_ned_message(
        0, dialect.MAV_FRAME_LOCAL_NED, 3576, 10.0, 20.0, 0, 0, 0, 0, 0, 0, 0, 0, 0
    )
    swarm.heard(from_system(echo, 1), 0.0)
    assert acknowledged(vehicle, setpoint)


# -- a station with vehicles served by threads, one process ---------------------------------------


def test_lockstep_in_one_process_ends_where_the_batch_simulator_ends(fleet, hub):
    n, seed, rule = 5, 4, RuleParams(sigma=1.5, u_max=4.5)
    start = random_start(n, seed)
    configs = [
        VehicleConfig(k + 1, tuple(start[k]), seed=seed, rule=rule, lockstep=True) for k in range(n)
    ]
    vehicles = fleet(configs, hub.port)
    scenario = dataclasses.replace(PAPER, vehicles=n)
    config = StationConfig(n, sim=SimParams(rule), lockstep=True, wait_s=30.0)
    results = Station(hub, config).run(scenario)
    runs = simulate_scenario(start, scenario, SimParams(rule), seed)
    assert [r.report.name for r in results] == [run.report.name for run in runs]
    assert [r.report.slots for r in results] == [run.report.slots for run in runs]
    assert all(r.report.reached and r.report.collisions == 0 for r in results)
    final = np.array([v.position for v in vehicles])
    assert np.abs(final - runs[-1].trajectory[-1]).max() <= 1e-9


def test_in_real_time_the_station_flies_a_line_and_the_vehicles_reach_it(fleet, hub):
    n = 4
    start = random_start(n, 2)
    configs = [VehicleConfig(k + 1, tuple(start[k]), slot_rate=20.0) for k in range(n)]
    vehicles = fleet(configs, hub.port)
    scenario = Scenario("line", n, 4000.0, (Step("line", Mode.CENTER),))
    config = StationConfig(n, slot_rate=20.0, wait_s=30.0)
    station = Station(hub, config)
    (result,) = station.run(scenario)
    assert result.report.reached and result.report.collisions == 0
    reported = station.swarm.positions(station.members)
    final = np.array([v.position for v in vehicles])
    assert np.abs(final - reported).max() < 1e-3  # reported (float32) where they really are
    assert all(v.armed for v in vehicles)


class SilenceOnTakeOff(NullObserver):
    """Clears `running` when the first phase starts: its vehicles fall silent in flight."""

    def __init__(self, running: threading.Event) -> None:
        self.running = running

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        if kind == EventKind.PHASE_STARTED:
            self.running.clear()


def test_a_vehicle_lost_in_flight_ends_the_run_under_the_abort_policy(fleet, hub):
    n, doomed = 3, threading.Event()
    doomed.set()
    start = random_start(n, 5)
    configs = [VehicleConfig(k + 1, tuple(start[k]), slot_rate=20.0) for k in range(n)]
    fleet(configs[:2], hub.port)
    fleet(configs[2:], hub.port, running=doomed)
    config = StationConfig(
        n, slot_rate=20.0, lost_after_s=0.5, wait_s=30.0, on_loss=LossPolicy.ABORT
    )
    station = Station(hub, config, SilenceOnTakeOff(doomed))
    scenario = Scenario("circle", n, 5000.0, (Step("circle", Mode.CENTER),))
    with pytest.raises(StationError, match="vehicle 3 lost"):
        station.run(scenario)
