"""The geofence: a simple polygon's inside and the paths that leave it, fence files (local and
GeoJSON) and the bad ones refused with a clear line, and a vehicle of ours holding at its fence."""

from __future__ import annotations

import json
import re
import threading
from pathlib import Path

import numpy as np
import pytest
from harness import Events, formation, from_system, until

from gcs.cli import main
from gcs.launcher import LaunchConfig, vehicles_command
from gcs.planning.fenced import phase_problem, scenario_problem
from gcs.planning.modes import Mode, PhaseKind
from gcs.planning.plan import Phase
from gcs.planning.scenario import Scenario, Step
from gcs.station import Station, StationConfig, StationError
from gcs.station.observer import EventKind
from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, to_geodetic
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from vehicle_sim.fence import Fence, load_fence
from vehicle_sim.vehicle import Vehicle, VehicleConfig

U_SHAPE = Fence(((0, 0), (100, 0), (100, 100), (60, 100), (60, 20), (40, 20), (40, 100), (0, 100)))
"""A square with a notch from the top down to y = 20 between x = 40 and 60."""


def test_inside_a_concave_fence_and_on_its_edges():
    points = np.array([[20, 80], [50, 80], [50, 10], [80, 80], [0, 50], [40, 60], [101, 50]])
    assert U_SHAPE.inside(points).tolist() == [True, False, True, True, True, True, False]
    assert U_SHAPE.contains(60.0, 100.0)  # a corner is on the fence


def test_a_path_across_the_notch_leaves_the_fence_though_both_ends_are_inside():
    assert U_SHAPE.leaves(np.array([20.0, 80.0]), np.array([80.0, 80.0]))
    assert not U_SHAPE.leaves(np.array([20.0, 80.0]), np.array([35.0, 5.0]))
    assert not U_SHAPE.leaves(np.array([20.0, 10.0]), np.array([80.0, 10.0]))
    assert not U_SHAPE.leaves(np.array([40.0, 20.0]), np.array([60.0, 20.0]))  # along its edge
    assert U_SHAPE.leaves(np.array([20.0, 10.0]), np.array([120.0, 10.0]))


def test_the_arena_is_a_rectangular_fence():
    arena = Fence.rectangle((-50.0, -50.0), (50.0, 50.0))
    assert arena.contains(50.0, -50.0) and not arena.contains(50.5, 0.0)
    assert arena.max_altitude is None


def write(tmp_path: Path, data: object, raw: str | None = None) -> Path:
    path = tmp_path / "fence.json"
    path.write_text(json.dumps(data) if raw is None else raw)
    return path


def test_a_local_fence_file_closed_as_geojson_rings_are(tmp_path):
    ring = [[0, 0], [100, 0], [100, 100], [0, 100], [0, 0]]
    fence = load_fence(write(tmp_path, {"polygon": ring, "max_altitude": 60}), DEFAULT_ORIGIN)
    assert fence == Fence(((0, 0), (100, 0), (100, 100), (0, 100)), 60)


def test_a_geojson_fence_is_converted_around_the_origin(tmp_path):
    corners = [(-200.0, -300.0), (400.0, -300.0), (400.0, 500.0), (-200.0, 500.0)]
    lonlat = []
    for north, east in [*corners, corners[0]]:
        latitude, longitude, _ = to_geodetic(DEFAULT_ORIGIN, north, east)
        lonlat.append([float(longitude), float(latitude)])
    feature = {
        "type": "Feature",
        "properties": {"max_altitude": 120},
        "geometry": {"type": "Polygon", "coordinates": [lonlat]},
    }
    for data in (feature, {"type": "FeatureCollection", "features": [feature]}):
        fence = load_fence(write(tmp_path, data), DEFAULT_ORIGIN)
        assert np.allclose(fence.vertices, corners, atol=0.01) and fence.max_altitude == 120


@pytest.mark.parametrize(
    ("data", "raw", "message"),
    [
        ({"polygon": [[0, 0], [100, 0], [100, 100], [0, 100]]}, None, "the polygon is open"),
        ({"polygon": [[0, 0], [100, 100], [100, 0], [0, 100], [0, 0]]}, None, "intersects itself"),
        (None, '{"polygon": [[0, 0], [NaN, 0], [100, 100], [0, 0]]}', "finite"),
        (None, '{"polygon": [[0, 0], [1, 0]', "is not JSON"),
        ({"type": "Point", "coordinates": [8.5, 47.4]}, None, "expected"),
        ({"polygon": [[0, 0], [1, 0], [0, 0]]}, None, "the polygon is open"),
        ({"polygon": [[0, 0], [1, 0], [2, 0], [0, 0]]}, None, "no area"),
        ({"polygon": [[0, 0], ["1", 0], [1, 1], [0, 0]]}, None, "number pairs"),
        ({"polygon": [[0, 0], [9, 0], [9, 9], [0, 0]], "max_altitude": -5}, None, "max_altitude"),
    ],
)
def test_a_bad_fence_file_is_refused_naming_the_file_and_the_problem(tmp_path, data, raw, message):
    path = write(tmp_path, data, raw)
    with pytest.raises(InputError, match=message) as refused:
        load_fence(path, DEFAULT_ORIGIN)
    assert str(path) in str(refused.value)


def test_a_missing_fence_file_is_refused(tmp_path):
    with pytest.raises(InputError, match="cannot read fence"):
        load_fence(tmp_path / "none.json", DEFAULT_ORIGIN)


def test_a_vehicle_whose_move_would_leave_its_fence_holds_at_it_and_says_so_once():
    vehicle = Vehicle(VehicleConfig(sysid=1, start=(20.0, 80.0), fence=U_SHAPE), 0.0)

    def tell(msg):
        return vehicle.receive(from_system(msg, GCS_SYSID, GCS_COMPID), 0.0)

    tell(dialect.MAVLink_command_long_message(1, VEHICLE_COMPID, 400, 0, 1, 0, 0, 0, 0, 0, 0))
    tell(dialect.MAVLink_formation_follow_message(1, VEHICLE_COMPID, 1, 0, 80.0, 80.0))
    states = [vehicle.decide(k * vehicle.slot_period) for k in range(60)]
    assert 30.0 < vehicle.position[0] <= 40.0 and vehicle.at_fence  # a step from the notch
    assert U_SHAPE.contains(*vehicle.position)
    assert states[-1].flags & dialect.FORMATION_STATE_FLAGS_WAITING
    said = [m.text for m in vehicle.watchdog(1.0) if m.get_type() == "STATUSTEXT"]
    assert len(said) == 1 and said[0].startswith("fence: holding at (")
    assert vehicle.watchdog(1.1) == []


# -- plans checked against the fence -------------------------------------------------------------

SQUARE = Fence(((-100, -100), (100, -100), (100, 100), (-100, 100)))


def line_scenario(*steps: Step) -> Scenario:
    return Scenario("fenced", 4, 8000.0, steps)


STARTS = np.array([[-20.0, -20.0], [20.0, -20.0], [20.0, 20.0], [-20.0, 20.0]])


def test_a_plan_inside_the_fence_passes_and_one_whose_slots_leave_it_is_named():
    assert scenario_problem(SQUARE, STARTS, line_scenario(Step("circle", Mode.CENTER))) is None
    far = line_scenario(Step("line"), Step("circle", Mode.CENTER, center=(300.0, 0.0)))
    assert problem_of(far) == "step 2, approach: robots 0, 1, 2, 3 would end outside it"
    wide = line_scenario(Step("line", area=90000.0))
    assert re.fullmatch(r"step 1, line \(center\): slots \d, \d are outside it", problem_of(wide))


def problem_of(scenario: Scenario) -> str:
    problem = scenario_problem(SQUARE, STARTS, scenario)
    assert problem is not None
    return problem


def test_a_path_across_a_notch_and_a_start_outside_are_named():
    starts = np.array([[20.0, 80.0], [10.0, 10.0], [90.0, 10.0], [20.0, 30.0]])
    goals = np.array([[80.0, 80.0], [10.0, 20.0], [90.0, 20.0], [25.0, 30.0]])
    phase = Phase("across", PhaseKind.CENTER, goals, 0.0)
    assert phase_problem(U_SHAPE, starts, phase) == "across: robot 0 would leave it on the way"
    outside = starts + [[0.0, 0.0], [0.0, 0.0], [20.0, 0.0], [0.0, 0.0]]
    assert scenario_problem(U_SHAPE, outside, line_scenario(Step("line"))) == (
        "robot 2 would start outside it"
    )


def test_the_launcher_refuses_a_plan_outside_the_fence_before_starting_anything(tmp_path):
    fence = write(tmp_path, {"polygon": [[-300, -300], [300, -300], [300, 300], [-300, 300],
                                         [-300, -300]]})  # fmt: skip
    done = formation("launch", f"--fence={fence}", "--no-log")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.splitlines()[-1] == (
        "formation launch: error: the plan leaves the fence: step 3, triangle (center): "
        "slot 0 is outside it"
    )
    assert "found" not in done.stderr  # no vehicle was started


def test_the_vehicles_a_launcher_starts_read_its_fence(tmp_path):
    fence = write(tmp_path, {"polygon": [[0, 0], [9, 0], [9, 9], [0, 0]]})
    config = LaunchConfig(StationConfig(4), fence_file=str(fence))
    command = vehicles_command(range(1, 5), 14550, STARTS, config)
    assert f"--fence={fence}" in command


def test_a_station_whose_plan_leaves_its_fence_lands_its_vehicles_and_says_why(fleet, hub):
    configs = [VehicleConfig(k + 1, tuple(STARTS[k]), slot_rate=20.0) for k in range(4)]
    vehicles = fleet(configs, hub.port)
    fence = Fence(((-60, -60), (60, -60), (60, 60), (-60, 60)))
    station = Station(hub, StationConfig(4, slot_rate=20.0, wait_s=30.0, fence=fence))
    with pytest.raises(StationError, match=r"the plan leaves the fence: step 1, line \(center\)"):
        station.run(line_scenario(Step("line", area=20000.0)))
    assert not any(vehicle.armed for vehicle in vehicles)
    assert all(np.array_equal(v.position, s) for v, s in zip(vehicles, STARTS, strict=True))


def test_the_operators_conversion_that_would_leave_the_fence_is_refused(fleet, hub):
    configs = [VehicleConfig(k + 1, tuple(STARTS[k]), slot_rate=20.0) for k in range(4)]
    fleet(configs, hub.port)
    events = Events()
    station = Station(hub, StationConfig(4, slot_rate=20.0, wait_s=30.0, fence=SQUARE), events)
    outcome: dict = {}
    steps = (Step("line"), Step("circle", Mode.CENTER))
    thread = threading.Thread(target=lambda: outcome.update(r=station.run(line_scenario(*steps))))
    thread.start()
    until(lambda: events.of(EventKind.PHASE_STARTED) or None)
    wide = {"command": "convert", "shape": "circle", "area": 90000.0}
    refused = station.operator.call(wide, "test")["results"]
    assert set(refused) == {"1", "2", "3", "4"} and refused["1"]["result"] == "refused"
    assert refused["1"]["reason"].startswith("the plan leaves the fence: step 1, circle (center)")
    assert station.operator.call({"command": "convert", "shape": "square"}, "test")["ok"]
    thread.join(timeout=120)
    assert [r.report.name for r in outcome["r"]][-2:] == ["square (center)", "circle (center)"]


def test_formation_plan_refuses_a_conversion_that_leaves_the_fence(tmp_path):
    fence = write(tmp_path, {"polygon": [[-300, -300], [300, -300], [300, 300], [-300, 300],
                                         [-300, -300]]})  # fmt: skip
    assert formation("plan", "--formation=circle", f"--fence={fence}").returncode == 0
    far = formation("plan", "--formation=circle", "--center=900,0", f"--fence={fence}")
    assert far.returncode == 2 and far.stderr.splitlines()[-1] == (
        "formation plan: error: the plan leaves the fence: approach: robots 0, 1, 2, 3, 4, 5, 6, "
        "7, 8, 9, 10, 11, 12, 13, 14 would end outside it"
    )


def test_a_flight_altitude_above_the_fences_ceiling_is_refused_before_anything_flies(
    tmp_path, capsys
):
    fence = write(tmp_path, {"polygon": [[-900, -900], [900, -900], [900, 900], [-900, 900],
                                         [-900, -900]], "max_altitude": 60})  # fmt: skip
    assert main(["gcs", f"--fence={fence}", "--altitude=50", "--altitude-step=6",
                 "--altitude-layers=3", "--no-log", "--wait=0"]) == 2  # fmt: skip
    (line,) = capsys.readouterr().err.splitlines()
    assert (
        line == "formation gcs: error: the flight altitude 62 m is above the fence's ceiling 60 m"
    )
