"""The station when vehicles fail or join: the loss policies as pure functions, and whole
stations flying vehicles served by threads that fall silent, join late, or outlive their GCS."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
from harness import LOW_ALTITUDE_M, Events

from gcs.planning import formations
from gcs.planning.modes import Mode, PhaseKind
from gcs.planning.orders import Orders, goals, orders_for
from gcs.planning.plan import form_phase
from gcs.planning.scenario import Scenario, Step
from gcs.station import Station, StationConfig, StationError
from gcs.station.membership import (
    MAX_ADMIT_BACKOFF,
    LossPolicy,
    admit_delay,
    leader_of,
    minimum_vehicles,
    orders_without,
    phase_without,
)
from gcs.station.observer import EventKind
from vehicle_sim.battery import BatteryParams
from vehicle_sim.failsafe import FailsafeTimes
from vehicle_sim.paper import random_start
from vehicle_sim.vehicle import VehicleConfig

RATE = 20.0

# -- the policies as pure functions -------------------------------------------------------------


def leader_orders(n: int = 8, seed: int = 3) -> tuple:
    positions = random_start(n, seed)
    formation = formations.make("square", n, 5000.0)
    phase = form_phase(positions, formation, PhaseKind.LEADER)
    return positions, phase, orders_for(phase, formation, positions)


def test_a_hole_keeps_every_other_vehicles_slot():
    _, phase, orders = leader_orders()
    formed = phase.goals  # everyone in its slot: every goal is where it is
    assert np.abs(goals(orders, formed) - formed).max() < 1e-3
    for robot in range(len(formed)):
        after = orders_without(orders, robot)
        kept = np.delete(formed, robot, axis=0)
        assert np.abs(goals(after, kept) - kept).max() < 1e-3
        assert (after.reference < len(kept)).all() and (after.reference < 0).sum() == 1


def test_a_lost_leaders_first_follower_leads_and_the_others_follow_it():
    positions, phase, orders = leader_orders()
    leader = leader_of(phase, orders)
    followers = np.flatnonzero(orders.reference == leader)
    after = orders_without(orders, leader)
    successor = followers[0] - (followers[0] > leader)
    assert leader_of(phase, after) == successor
    for f in followers[1:]:
        assert after.reference[f - (f > leader)] == successor


def test_a_chain_of_references_survives_losing_its_middle():
    orders = Orders(np.array([-1, 0, 1, 2]), np.array([[5.0, 5.0], [1, 0], [1, 0], [1, 0]]))
    after = orders_without(orders, 1)
    assert after.reference.tolist() == [-1, 0, 1]
    assert after.target.tolist() == [[5, 5], [2, 0], [1, 0]]
    positions = np.array([[5.0, 5.0], [7.0, 5.0], [8.0, 5.0]])
    assert goals(after, positions).tolist() == [[5, 5], [7, 5], [8, 5]]


def test_a_holed_phase_drops_the_lost_vehicles_goal_and_renumbers_its_leader():
    positions, phase, orders = leader_orders()
    leader = phase.arrangement.leader
    holed = phase_without(phase, 0)
    assert len(holed.goals) == len(phase.goals) - 1
    assert np.array_equal(holed.goals, phase.goals[1:])
    assert holed.arrangement.leader == (None if leader == 0 else leader - 1)


def test_the_smallest_swarm_is_what_every_formation_of_the_scenario_allows(tmp_path):
    def smallest(*shapes: str, vehicles: int = 15) -> int:
        return minimum_vehicles(Scenario("s", vehicles, 5000.0, tuple(Step(s) for s in shapes)))

    assert smallest("line") == 2
    assert smallest("line", "square") == 4
    slots = tmp_path / "five.json"
    slots.write_text("[[0, 0], [10, 0], [0, 10], [10, 10], [5, 5]]")
    assert smallest("line", str(slots), vehicles=5) == 5  # a slots file: its size, no fewer


def test_a_flapping_vehicle_waits_twice_as_long_each_time_it_is_lost_up_to_a_bound():
    delays = [admit_delay(3.0, losses) for losses in range(8)]
    assert delays[:4] == [3.0, 3.0, 6.0, 12.0]
    assert max(delays) == 3.0 * MAX_ADMIT_BACKOFF


# -- whole stations, vehicles on threads --------------------------------------------------------


class Silencing(Events):
    """Keeps every event; silences `running` (its vehicles) when phase `silence_at` starts."""

    def __init__(self, running: threading.Event | None = None, silence_at: int = 1) -> None:
        super().__init__()
        self.running = running
        self.silence_at = silence_at

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        super().event(time_s, kind, data)
        if kind == EventKind.PHASE_STARTED and data["phase"] == self.silence_at and self.running:
            self.running.clear()


def configs(n: int, seed: int = 5, **options) -> list[VehicleConfig]:
    start = random_start(n, seed)
    return [
        VehicleConfig(k + 1, tuple(start[k]), seed=seed, slot_rate=RATE, **options)
        for k in range(n)
    ]


def fly(fleet, hub, scenario, n, doomed=(), on_loss=LossPolicy.REPLAN, **config):
    """Fly with n vehicles of which the system ids in `doomed` fall silent when phase 1 starts."""
    running = threading.Event()
    running.set()
    everyone = configs(n)
    fleet([c for c in everyone if c.sysid not in doomed], hub.port)
    fleet([c for c in everyone if c.sysid in doomed], hub.port, running=running)
    events = Silencing(running)
    settings = dict(slot_rate=RATE, lost_after_s=0.5, wait_s=30.0, on_loss=on_loss) | config
    station = Station(hub, StationConfig(n, **settings), events)
    return station, station.run(scenario), events


def circles(n: int) -> Scenario:
    return Scenario("circles", n, 5000.0, (Step("circle"), Step("line")))


def test_replan_a_lost_vehicle_and_the_others_finish_every_phase(fleet, hub):
    station, results, events = fly(fleet, hub, circles(5), 5, doomed={3})
    first, *rest = results
    assert first.interrupted and first.vehicles == 5
    assert [r.report.name for r in rest] == ["circle (center)", "line (center)"]
    assert all(r.report.reached and r.vehicles == 4 for r in rest)
    assert all(r.report.collisions == 0 for r in results)
    assert station.members == [1, 2, 4, 5]
    (replanned,) = events.of(EventKind.REPLANNED)
    assert replanned["lost"] == [3] and not replanned["hole"] and replanned["after_s"] < 1.0
    plans = events.of(EventKind.PLAN_COMPUTED)
    assert [len(p["goals"]) for p in plans] == [5, 4, 4]


def test_hole_the_others_keep_their_slots_and_the_next_step_is_planned_for_four(fleet, hub):
    station, results, events = fly(fleet, hub, circles(5), 5, doomed={3}, on_loss="hole")
    first, holed, line = results
    assert first.interrupted and holed.report.reached and line.report.reached
    plans = events.of(EventKind.PLAN_COMPUTED)
    before, after = plans[0]["goals"], plans[1]["goals"]
    assert set(after) == {1, 2, 4, 5}
    assert all(np.allclose(after[s], before[s]) for s in after)
    assert events.of(EventKind.REPLANNED)[0]["hole"]
    assert len(plans[2]["goals"]) == 4


def test_the_operators_leader_lost_gets_a_successor(fleet, hub):
    scenario = Scenario("square", 5, 5000.0, (Step("square", Mode.LEADER, leader=0),))
    station, results, events = fly(fleet, hub, scenario, 5, doomed={1}, min_vehicles=4)
    first, again = results
    assert first.interrupted and again.report.reached and again.report.collisions == 0
    plans = events.of(EventKind.PLAN_COMPUTED)
    assert plans[0]["leader"] == 1 and plans[1]["leader"] in (2, 3, 4, 5)


def test_below_the_smallest_swarm_the_run_ends_with_a_sentence(fleet, hub):
    scenario = Scenario("square", 4, 5000.0, (Step("square", Mode.LEADER),))
    with pytest.raises(
        StationError, match=r"3 left after losing vehicle\(s\) 4: the run needs at least 4 vehicles"
    ):
        fly(fleet, hub, scenario, 4, doomed={4})


def test_a_late_vehicle_is_admitted_and_the_phase_planned_again_with_it(fleet, hub):
    everyone = configs(4)
    fleet(everyone[:3], hub.port)
    events = Events()
    late = threading.Timer(0.7, lambda: fleet(everyone[3:], hub.port))
    config = StationConfig(
        4, slot_rate=RATE, wait_s=0.5, admit_after_s=0.5, altitude=LOW_ALTITUDE_M
    )
    station = Station(hub, config, events)
    late.start()
    try:
        results = station.run(circles(4))
    finally:
        late.cancel()
    assert results[0].vehicles == 3 and results[0].interrupted
    assert results[-1].vehicles == 4 and results[-1].report.reached
    assert events.of(EventKind.VEHICLE_ADMITTED) == [{"vehicle": 4}]
    assert events.of(EventKind.REPLANNED)[0]["admitted"] == [4]


def test_a_new_station_takes_over_the_vehicles_where_they_hold(fleet, hub):
    class Crash(Exception):
        pass

    class CrashMidPhase(Events):
        def scene(self, time_s, positions, goals, slots, references, altitudes):
            if len(self.of(EventKind.PHASE_STARTED)) == 2:
                raise Crash

    steps = (Step("circle", Mode.LEADER), Step("line", Mode.LEADER))
    scenario = Scenario("leaders", 4, 5000.0, steps)
    vehicles = fleet(configs(4), hub.port)
    config = StationConfig(4, slot_rate=RATE, wait_s=30.0)
    with pytest.raises(Crash):
        Station(hub, config, CrashMidPhase()).run(scenario)
    assert {v.newest_phase for v in vehicles} == {2}
    taken_over = Events()
    results = Station(hub, config, taken_over).run(scenario)
    assert all(r.report.reached and r.report.collisions == 0 for r in results)
    # A vehicle ignores a phase older than its newest: the new station numbers on from it.
    assert [e["phase"] for e in taken_over.of(EventKind.PHASE_STARTED)] == [3, 4]
    assert {v.newest_phase for v in vehicles} == {4}


def test_a_vehicle_holding_in_its_failsafe_is_resumed_by_the_next_order(fleet, hub):
    # The GCS's heartbeat is 1 Hz, so with a 0.6 s timeout every vehicle keeps falling into
    # its failsafe between heartbeats: the phase completes only if the station resumes them.
    times = FailsafeTimes(gcs_timeout_s=0.6, land_after_s=60.0)
    fleet(configs(4, failsafe=times), hub.port)
    scenario = Scenario("line", 4, 5000.0, (Step("line", Mode.LEADER),))
    events = Events()
    station = Station(hub, StationConfig(4, slot_rate=RATE, wait_s=30.0), events)
    (result,) = station.run(scenario)
    assert result.report.reached and result.report.collisions == 0
    held = [e for e in events.of(EventKind.VEHICLE_STATUS) if "holding" in e["text"]]
    assert held, "no vehicle ever held: the test shows nothing"


class Scenes(Events):
    """Every event, and every slot's reported positions by vehicle."""

    def __init__(self) -> None:
        super().__init__()
        self.scenes: list[dict] = []

    def scene(self, time_s, positions, goals, slots, references, altitudes) -> None:
        self.scenes.append(dict(positions))


@pytest.mark.parametrize("lockstep", [False, True], ids=["real time", "lockstep"])
def test_a_vehicle_low_on_battery_flies_home_and_lands_while_the_rest_plan_again(
    fleet, hub, lockstep
):
    everyone = configs(5, lockstep=lockstep)
    tired = BatteryParams(endurance_s=40.0, start=0.28, spread=0.0)  # 25% 1.2 s after arming
    everyone[2] = dataclasses.replace(everyone[2], battery=tired)
    vehicles = fleet(everyone, hub.port)
    events = Scenes()
    config = StationConfig(
        5,
        slot_rate=RATE,
        lockstep=lockstep,
        lost_after_s=0.5,
        wait_s=30.0,
        battery_min=0.0,
        altitude=LOW_ALTITUDE_M,
    )
    station = Station(hub, config, events)
    first, *rest = station.run(circles(5))
    assert first.interrupted and first.vehicles == 5
    assert [r.report.name for r in rest] == ["circle (center)", "line (center)"]
    assert all(r.report.reached and r.vehicles == 4 and r.report.collisions == 0 for r in rest)
    (left,) = events.of(EventKind.VEHICLE_REFUSED)
    assert left["vehicle"] == 3 and left["reason"].endswith("%: returning home")
    (home,) = events.of(EventKind.VEHICLE_HOME)
    assert home["vehicle"] == 3
    tired_vehicle = vehicles[2]
    assert not tired_vehicle.armed and tired_vehicle.battery.percent >= 10
    assert np.hypot(*(tired_vehicle.position - everyone[2].start)) <= 0.5
    flown_home = [scene for scene in events.scenes if 3 in scene and len(scene) == 5]
    assert flown_home, "the vehicle flying home is in the scene beside the four"
    closest = min(
        np.hypot(*np.subtract(scene[3], scene[other])) for scene in flown_home for other in scene
        if other != 3
    )  # fmt: skip
    assert closest >= config.sim.collision_distance
