"""The paper's density by default: `--vehicles N` without `--area` scales the scene to N (area,
start square, far center, arena) in every command, and leaves the paper's 15 unchanged."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from harness import receive

from gcs.cli import build_parser, main
from gcs.commands.gcs import named_scenario, scenario_of
from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.launcher import LaunchConfig, vehicles_command
from gcs.planning.scenario import PAPER, paper_scenario
from gcs.station import StationConfig
from protocol.errors import InputError
from protocol.link import DATAGRAM_COST_BYTES, RECV_BUFFER_BYTES, Link, receive_buffer_for
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect
from vehicle_sim import paper
from vehicle_sim.command import plain_config, vehicle_config
from vehicle_sim.fence import Fence
from vehicle_sim.options import default_starts, fence
from vehicle_sim.params import RuleParams
from vehicle_sim.rates import (
    SLOT_RATES,
    setpoint_period_for,
    setpoint_timeout_for,
    slot_rate_for,
    swarm_frame_rate,
    telemetry_rate_for,
)


def formation(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_at_15_vehicles_the_scene_is_the_papers_to_the_last_bit():
    assert paper.area_for(15) == paper.AREA
    assert paper.start_side_for(15) == paper.START_SIDE
    assert paper.far_center_for(15) == paper.FAR_CENTER
    assert paper.arena_for(15) == (paper.ARENA_LOW, paper.ARENA_HIGH)
    assert named_scenario(None, None) == named_scenario("paper", 15) == PAPER


@pytest.mark.parametrize("n", [60, 135, 960])
def test_every_length_of_the_scene_grows_with_the_square_root_of_n(n):
    k = np.sqrt(n / 15)  # 2, 3, 8
    assert paper.area_for(n) == pytest.approx(paper.AREA * n / 15)
    assert paper.start_side_for(n) == pytest.approx(300 * k)
    assert paper.far_center_for(n) == pytest.approx((-100 * k, 0.0))
    low, high = paper.arena_for(n)
    assert (low, high) == (pytest.approx((-400 * k,) * 2), pytest.approx((700 * k,) * 2))


@pytest.mark.process
def test_plan_with_more_vehicles_spreads_the_start_and_sizes_the_formation():
    done = formation("plan", "--vehicles", "60", "--formation", "circle", "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    start, slots = np.array(data["start"]), np.array(data["phases"][-1]["goals"])
    assert start.min() >= 0 and start.max() <= 600 and start.max() > 450
    radius = np.hypot(*(slots - slots.mean(axis=0)).T)
    assert radius == pytest.approx(np.sqrt(paper.area_for(60) / np.pi))


@pytest.mark.process
def test_an_area_given_is_flown_whatever_the_count():
    done = formation("plan", "--vehicles", "60", "--area=28800", "--json")
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    slots = np.array(data["phases"][-1]["goals"])
    assert np.ptp(slots[:, 0]) == pytest.approx(np.sqrt(28800.0), rel=1e-6)


@pytest.mark.process
def test_a_thousand_vehicles_are_placed_at_the_papers_density():
    """Before: "cannot place 1000 vehicles 10.0 m apart in a 300.0 x 300.0 area"."""
    done = formation("plan", "--vehicles", "1000", "--formation", "triangle", "--json")
    assert done.returncode == 0, done.stderr
    start = np.array(json.loads(done.stdout)["start"])
    assert start.shape == (1000, 2) and start.max() <= paper.start_side_for(1000)


def test_the_paper_scenario_for_n_vehicles_scales_its_area_and_far_center():
    scenario = named_scenario("paper", 60)
    assert (scenario.vehicles, scenario.area) == (60, paper.area_for(60))
    assert scenario.steps[-1].center == pytest.approx((-200.0, 0.0))
    assert [s.formation for s in scenario.steps] == [s.formation for s in PAPER.steps]


def test_gcs_with_one_formation_takes_the_density_unless_area_is_given():
    args = build_parser().parse_args(["gcs", "--formation", "square", "--vehicles", "60"])
    assert scenario_of(args).area == paper.area_for(60)
    args = build_parser().parse_args(["gcs", "--formation", "square", "--area", "5000"])
    assert scenario_of(args).area == 5000.0


def test_a_vehicle_of_a_large_swarm_flies_in_the_scaled_arena_from_the_launchers_start():
    n, seed = 250, 7
    starts = paper.random_start(n, seed, side=paper.start_side_for(n))
    config = LaunchConfig(StationConfig(n), seed=seed)
    command = vehicles_command(range(201, 251), 14550, starts[200:], config)
    assert "--vehicles=250" in command
    args = build_parser().parse_args(
        ["vehicles", "--count=50", "--first-sysid=201", "--vehicles=250", "--seed=7"]
    )
    assert np.array_equal(default_starts(args, range(201, 251)), starts[200:])
    low, high = paper.arena_for(n)
    assert fence(args) == Fence.rectangle(low, high)
    far = tuple(starts.max(axis=0))  # past the 15-vehicle arena's 700 m
    assert vehicle_config(args, 250, far).fence.contains(*far) and max(far) > 700
    alone = build_parser().parse_args(["vehicles", "--count=1"])
    with pytest.raises(InputError, match="outside the fence"):
        vehicle_config(alone, 1, far)


def test_an_arena_corner_given_overrides_the_scaled_one():
    args = build_parser().parse_args(["vehicle", "--sysid=1", "--vehicles=60", "--arena-max=50,60"])
    assert fence(args) == Fence.rectangle(paper.arena_for(60)[0], (50.0, 60.0))


def test_the_slot_rate_by_default_keeps_the_swarms_decisions_bounded():
    """The fastest of the rates a station steps through, up to 6 a second, at which the swarm
    decides at most 1500 times a second; given, the rate wins."""
    sizes = (15, 250, 251, 500, 1000, 4000)
    assert [slot_rate_for(n) for n in sizes] == [6.0, 6.0, 5.0, 3.0, 1.5, 0.25]
    for n in range(2, 4001):
        assert slot_rate_for(n) in SLOT_RATES and slot_rate_for(n) <= 6.0
        assert n * slot_rate_for(n) <= 1500.0 or slot_rate_for(n) == SLOT_RATES[-1]
    parse = build_parser().parse_args
    args = parse(["vehicles", "--count=3", "--vehicles=1000"])
    assert vehicle_config(args, 1, (0.0, 0.0)).slot_rate == 1.5
    args = parse(["vehicles", "--count=3", "--vehicles=1000", "--slot-rate=4"])
    assert vehicle_config(args, 1, (0.0, 0.0)).slot_rate == 4.0
    assert LaunchConfig(StationConfig(1000, slot_rate=slot_rate_for(1000))).swarm.slot_rate == 1.5


def test_the_setpoint_stream_and_its_timeout_keep_the_swarms_setpoints_bounded():
    """PX4's 1 s and a 0.4 s stream up to 200 vehicles; beyond, 500 setpoints a second for the
    swarm and 2.5 stream periods of patience; a stock autopilot keeps its own 1 s."""
    sizes = (15, 200, 250, 1000)
    assert [setpoint_period_for(n) for n in sizes] == [0.4, 0.4, 0.5, 2.0]
    assert [setpoint_timeout_for(n) for n in sizes] == [1.0, 1.0, 1.25, 5.0]
    assert StationConfig(1000).order_period_s == 2.0 and StationConfig(15).order_period_s == 0.4
    parse = build_parser().parse_args
    args = parse(["vehicles", "--count=3", "--vehicles=1000"])
    assert vehicle_config(args, 1, (0.0, 0.0)).failsafe.setpoint_timeout_s == 5.0
    args = parse(["vehicles", "--count=3", "--vehicles=1000", "--setpoint-timeout=2"])
    assert vehicle_config(args, 1, (0.0, 0.0)).failsafe.setpoint_timeout_s == 2.0
    args = parse(["vehicles", "--count=3", "--vehicles=1000", "--plain"])
    assert plain_config(args, 1, (0.0, 0.0)).setpoint_timeout_s == 1.0


def test_telemetry_keeps_the_swarms_total_rate_bounded():
    assert telemetry_rate_for(15) == 10.0  # the paper's swarm: unchanged
    assert [telemetry_rate_for(n) for n in (50, 100, 250)] == [10.0, 5.0, 2.0]
    for n in range(1, 251):
        assert n * telemetry_rate_for(n) == pytest.approx(min(10.0 * n, 500.0))
    args = build_parser().parse_args(["vehicles", "--count=3", "--vehicles=250"])
    assert vehicle_config(args, 1, (0.0, 0.0)).telemetry_rate == 2.0


@pytest.mark.parametrize(
    "argv, problem",
    [
        (["vehicle", "--sysid=1", "--vehicles=0"], "--vehicles must be at least 1, got 0"),
        (["vehicles", "--count=2", "--vehicles=-3"], "--vehicles must be at least 1, got -3"),
        (["vehicle", "--sysid=1", "--telemetry-rate=0"], "--telemetry-rate must be > 0, got 0.0"),
        *[
            ([command, "--vehicles=4", f"--slot-rate={rate}", "--no-log"], problem)
            for command in ("launch", "gcs")
            for rate, problem in [
                ("0", "--slot-rate must be > 0, got 0.0"),
                ("-1", "--slot-rate must be > 0, got -1.0"),
                ("nan", "--slot-rate must be > 0, got nan"),
                ("inf", "--slot-rate must be > 0, got inf"),
            ]
        ],
    ],
)
def test_bad_swarm_options_are_one_line_and_status_2(argv, problem, capsys):
    assert main(argv) == 2
    assert capsys.readouterr().err == f"formation {argv[0]}: error: {problem}\n"


@pytest.mark.skipif(not Path("/proc/sys/net/core/rmem_max").exists(), reason="Linux buffers")
def test_the_stations_receive_buffer_holds_two_seconds_of_a_250_vehicle_swarm():
    """Sized by receive_buffer_for, granted up to what Linux allows, and it really holds that many
    frames queued while the station does not read (a plan, say)."""
    rate = swarm_frame_rate(250, 6.0)  # a state a slot, 2 Hz of 3 telemetry messages, the beat
    assert rate == 250 * (6 + 3 * 2 + 4)
    asked = receive_buffer_for(rate)
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    with Link(
        "udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID,
        receive_buffer=asked,
    ) as station:  # fmt: skip
        granted = station.receive_buffer_bytes
        assert granted == 2 * min(asked, rmem_max) > 2 * RECV_BUFFER_BYTES
        queued = min(int(rate * 2), granted // DATAGRAM_COST_BYTES) - 10
        state = dialect.MAVLink_formation_state_message(1, 0, 0.0, 0.0, 0.0, 0.0, 0)
        with Link(f"udpout:127.0.0.1:{station.port}", source_system=1, source_component=1) as v:
            for _ in range(queued):
                v.send(state)
        received = receive(station, lambda got: len(got) >= queued)
    assert len(received) == queued and station.stats.rx_dropped == 0


def test_the_square_to_circle_of_250_that_waited_for_good_now_reaches():
    """Seed 0 at the paper's density: two vehicles waited for good on lower ids' goals without
    giving way (docs/follower-rule.md#giving-way)."""
    n, seed = 250, 0
    start = paper.random_start(n, seed, side=paper.start_side_for(n))
    scenario = replace(paper_scenario(n), steps=paper_scenario(n).steps[:2])
    for rule, reached in ((RuleParams(give_way=0.0), False), (RuleParams(), True)):
        runs = simulate_scenario(start, scenario, SimParams(rule, max_slots=600), seed)
        assert [run.report.reached for run in runs] == [True, reached]
        assert sum(run.report.collisions for run in runs) == 0
