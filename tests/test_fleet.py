"""Many vehicles in one process (`vehicle_sim.fleet`, `formation vehicles`): deciding together
moves each vehicle as it would move alone, each vehicle is its own MAVLink system on its own
socket, and in lockstep a fleet ends where the batch simulator ends, in a thread and as a
process; a fleet of plain autopilots flies its setpoints as lone ones do. The launcher spreads
its vehicles over such processes, one kind in each, and reports every vehicle of one that
dies."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import signal
import threading
import time
from collections.abc import Iterator
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from harness import from_system, receive
from test_process_launch import vehicle_pids

from gcs.cli import main
from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.launcher import MAX_PER_PROCESS, by_kind, spread
from gcs.planning.scenario import PAPER
from gcs.station import Station, StationConfig
from gcs.station.observer import NullObserver
from protocol.errors import InputError
from protocol.impair import Impairment
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, StateFlag, dialect
from protocol.messages import position_target
from vehicle_sim import slot_decisions
from vehicle_sim.autopilot import PlainConfig
from vehicle_sim.common import CommonConfig
from vehicle_sim.firmware import ARDUPILOT
from vehicle_sim.fleet import IMPAIRED_WAIT_S, Fleet, serve_fleet
from vehicle_sim.paper import random_start
from vehicle_sim.params import RuleParams
from vehicle_sim.process import MAX_WAIT_S, open_link, vehicle_of
from vehicle_sim.slot_decisions import decide_together
from vehicle_sim.vehicle import Vehicle, VehicleConfig

RULE = RuleParams(sigma=1.5, u_max=4.5)
ARM = dialect.MAV_CMD_COMPONENT_ARM_DISARM


def from_gcs(msg):
    return from_system(msg, GCS_SYSID, GCS_COMPID)


def arm_command(sysid: int):
    return dialect.MAVLink_command_long_message(sysid, VEHICLE_COMPID, ARM, 0, 1, 0, 0, 0, 0, 0, 0)


def crowd(now: float = 0.0) -> list[Vehicle]:
    """Eight vehicles 12 m apart crossing to each other's side (so they steer around each other):
    six armed with setpoints, one following vehicle 1, one disarmed following it too."""
    start = [(x, y) for x in (0.0, 12.0, 24.0) for y in (0.0, 12.0, 24.0)][:8]
    vehicles = [
        Vehicle(VehicleConfig(k + 1, start[k], seed=7, rule=RULE, lockstep=True), now)
        for k in range(8)
    ]
    for vehicle in vehicles[:7]:
        vehicle.receive(from_gcs(arm_command(vehicle.sysid)), now)
    for vehicle in vehicles[:6]:  # mirrored through (14, 10)
        x, y = vehicle.config.start
        vehicle.receive(from_gcs(position_target(vehicle.sysid, 28.0 - x, 20.0 - y)), now)
    for vehicle in vehicles[6:]:  # the last is not armed: it keeps its goal, does not move
        follow = dialect.MAVLink_formation_follow_message(
            vehicle.sysid, VEHICLE_COMPID, 1, 1, 5.0, 5.0
        )
        vehicle.receive(from_gcs(follow), now)
    return vehicles


def relay(vehicles: list[Vehicle], states: list) -> None:
    """Every state to every other vehicle, as a router that copies everything would."""
    for sender, state in zip(vehicles, states, strict=True):
        for vehicle in vehicles:
            vehicle.receive(from_system(state, sender.sysid, VEHICLE_COMPID), 0.0)


def test_deciding_together_moves_each_vehicle_bit_for_bit_as_it_moves_alone(monkeypatch):
    alone, together = crowd(), crowd()
    calls = []
    rule = slot_decisions.slot_moves

    def counted(ids, *args, **kwargs):
        calls.append(len(ids))
        return rule(ids, *args, **kwargs)

    for _ in range(12):
        single = [vehicle.decide(0.0) for vehicle in alone]
        monkeypatch.setattr(slot_decisions, "slot_moves", counted)
        batched = decide_together(together, 0.0)
        monkeypatch.setattr(slot_decisions, "slot_moves", rule)
        assert [s.to_dict() for s in batched] == [s.to_dict() for s in single]
        relay(alone, single)
        relay(together, batched)
    # Once a slot for the armed ones with a goal: the follower has one once 1's state came.
    assert calls == [6] + [7] * 11
    assert [list(v.position) for v in together] == [list(v.position) for v in alone]
    moved = [np.hypot(*(v.position - v.config.start)) for v in together]
    assert min(moved[:7]) > 2.0 and moved[7] == 0.0


def test_deciding_together_groups_vehicles_by_slot():
    vehicles, lone = crowd(), crowd()[3]
    vehicles[3].slot = lone.slot = 40  # a different slot draws different noise
    together = decide_together(vehicles, 0.0)
    assert together[3].to_dict() == lone.decide(0.0).to_dict()


def test_a_fleet_keeps_one_clock(hub):
    configs = [VehicleConfig(1, (0.0, 0.0)), VehicleConfig(2, (20.0, 0.0), lockstep=True)]
    links = links_to(hub.port, configs)
    with pytest.raises(InputError, match="one clock"):
        Fleet([Vehicle(c, 0.0) for c in configs], links, 0.0)
    for link in links:
        link.close()


def lockstep_fleet(hub, configs) -> Fleet:
    """A fleet on loopback links to the hub, announced, and known to the hub."""
    links = links_to(hub.port, configs)
    fleet = Fleet([Vehicle(c, time.monotonic()) for c in configs], links, time.monotonic())
    fleet.start(time.monotonic())  # each announces itself, its state last
    receive(hub, lambda got: {r.msg.get_srcSystem() for r in states(got)} >= {1, 2})
    return fleet


def states(got: list, sysid: int | None = None) -> list:
    return [
        r
        for r in got
        if r.msg.get_type() == "FORMATION_STATE" and sysid in (None, r.msg.get_srcSystem())
    ]


def test_frames_after_a_tick_wait_for_its_decision_as_in_a_process_of_its_own(hub):
    configs = [VehicleConfig(k, (10.0 * k, 0.0), lockstep=True) for k in (1, 2)]
    fleet = lockstep_fleet(hub, configs)
    frames = [
        arm_command(1),
        position_target(1, 10.0, 100.0),
        dialect.MAVLink_formation_tick_message(0, 0),
        position_target(1, 10.0, -100.0),
    ]
    for msg in frames:  # on loopback each is queued on vehicle 1's socket once sent
        hub.send(msg, to=1)
    fleet.receive(fleet.members, time.monotonic)
    got = [r.msg.to_dict() for r in states(receive(hub, lambda g: len(states(g, 1)) == 3), 1)]
    alone = Vehicle(configs[0], 0.0)
    expected = [m for msg in frames for m in alone.receive(from_gcs(msg), 0.0)]
    sent = [from_system(m, 1, VEHICLE_COMPID) for m in expected]
    assert got == [m.to_dict() for m in sent if m.get_type() == "FORMATION_STATE"]
    assert got[1]["next_y"] > 0 and got[2]["y"] == got[1]["next_y"]  # then the new goal
    for member in fleet.members:
        member.link.close()


class Counting(NullObserver):
    """Every system id a frame came from, and where from."""

    def __init__(self) -> None:
        self.addresses: dict[int, set] = {}

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        if direction == "rx" and msg is not None:
            self.addresses.setdefault(msg.get_srcSystem(), set()).add(peer)


@contextlib.contextmanager
def served(
    configs: list[CommonConfig], port: int, impairment: Impairment | None = None
) -> Iterator[list]:
    """These vehicles (plain for PlainConfigs) as one fleet, served by one thread on loopback
    links to the port (with this impairment), until the block ends."""
    links = links_to(port, configs, impairment)
    vehicles = [vehicle_of(c, time.monotonic()) for c in configs]
    flying = threading.Event()
    flying.set()
    thread = threading.Thread(target=serve_fleet, args=(vehicles, links, flying.is_set))
    thread.start()
    try:
        yield vehicles
    finally:
        flying.clear()
        thread.join(timeout=10)
        for link in links:
            link.close()


def links_to(port: int, configs: list[CommonConfig], impairment: Impairment | None = None):
    return [open_link(c, f"udpout:127.0.0.1:{port}", impairment=impairment) for c in configs]


def test_in_lockstep_a_fleet_in_one_thread_ends_where_the_batch_simulator_ends(hub):
    n, seed = 6, 4
    start = random_start(n, seed)
    configs = [
        VehicleConfig(k + 1, tuple(start[k]), seed=seed, rule=RULE, lockstep=True) for k in range(n)
    ]
    scenario = dataclasses.replace(PAPER, vehicles=n)
    observer = Counting()
    config = StationConfig(n, sim=SimParams(RULE), lockstep=True, wait_s=30.0)
    station = Station(hub, config, observer)
    with served(configs, hub.port) as vehicles:
        results = station.run(scenario)
    runs = simulate_scenario(start, scenario, SimParams(RULE), seed)
    assert [r.report.slots for r in results] == [run.report.slots for run in runs]
    assert all(r.report.reached and r.report.collisions == 0 for r in results)
    final = np.array([v.position for v in vehicles])
    assert np.abs(final - runs[-1].trajectory[-1]).max() <= 1e-9
    # Six systems, each from a socket of its own, with sequence numbers of its own.
    assert sorted(observer.addresses) == list(range(1, n + 1))
    assert len(set.union(*observer.addresses.values())) == n
    assert station.summary()["missing_frames"] == 0


def test_in_real_time_a_fleet_keeps_every_vehicles_clocks(hub):
    configs = [VehicleConfig(k, (20.0 * k, 0.0), slot_rate=20.0) for k in (1, 2, 3)]
    with served(configs, hub.port):
        got = receive(hub, lambda g: all(len(decided(g, k)) >= 10 for k in (1, 2, 3)))
    for sysid in (1, 2, 3):
        frames = [r.msg for r in got if r.msg.get_srcSystem() == sysid]
        kinds = {m.get_type() for m in frames}
        assert {"HEARTBEAT", "EXTENDED_SYS_STATE", "LOCAL_POSITION_NED"} <= kinds
        assert [m.slot for m in decided(got, sysid)] == list(range(len(decided(got, sysid))))
        seqs = [m.get_seq() for m in frames]
        assert all((b - a) % 256 == 1 for a, b in pairwise(seqs))  # its own, without gaps


def test_a_fleet_of_plain_autopilots_arms_takes_guided_and_flies_to_its_setpoints(hub):
    configs = [
        PlainConfig(k, (20.0 * k, 0.0), firmware=ARDUPILOT, max_speed=50.0, boot_s=0.0)
        for k in (1, 2)
    ]
    guided = (dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT.setpoint_mode)
    with served(configs, hub.port) as vehicles:
        receive(hub, lambda g: {r.msg.get_srcSystem() for r in g} == {1, 2})
        for sysid in (1, 2):
            hub.send(arm_command(sysid), to=sysid)
            mode = [dialect.MAV_CMD_DO_SET_MODE, 0, *guided, 0, 0, 0, 0, 0]
            hub.send(dialect.MAVLink_command_long_message(sysid, VEHICLE_COMPID, *mode), to=sysid)
            takeoff = [dialect.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 10.0]
            hub.send(
                dialect.MAVLink_command_long_message(sysid, VEHICLE_COMPID, *takeoff), to=sysid
            )
            hub.send(position_target(sysid, 20.0 * sysid, 30.0, -10.0), to=sysid)

        def there(got: list) -> bool:
            last = {r.msg.get_srcSystem(): r.msg for r in got if r.msg.get_type() == "HEARTBEAT"}
            return all(v.position[1] == 30.0 for v in vehicles) and len(last) == 2

        got = receive(hub, there)
    acks = [r.msg for r in got if r.msg.get_type() == "COMMAND_ACK"]
    assert sorted((a.get_srcSystem(), a.command, a.result) for a in acks) == sorted(
        (k, cmd, dialect.MAV_RESULT_ACCEPTED)
        for k in (1, 2)
        for cmd in (ARM, dialect.MAV_CMD_DO_SET_MODE, dialect.MAV_CMD_NAV_TAKEOFF)
    )
    assert {
        r.msg.get_srcSystem() for r in got if r.msg.get_type() == "POSITION_TARGET_LOCAL_NED"
    } == {1, 2}
    assert not [r for r in got if r.msg.get_type().startswith("FORMATION_")]
    for sysid in (1, 2):  # each its own system: an ArduPilot, its own sequence numbers
        frames = [r.msg for r in got if r.msg.get_srcSystem() == sysid]
        beats = [m for m in frames if m.get_type() == "HEARTBEAT"]
        assert {m.autopilot for m in beats} == {dialect.MAV_AUTOPILOT_ARDUPILOTMEGA}
        seqs = [m.get_seq() for m in frames]
        assert all((b - a) % 256 == 1 for a, b in pairwise(seqs))
    assert [v.mode for v in vehicles] == ["GUIDED", "GUIDED"]


def test_an_impaired_fleet_delivers_what_its_links_hold_back(hub):
    configs = [VehicleConfig(k, (20.0 * k, 0.0), slot_rate=20.0) for k in (1, 2)]
    with served(configs, hub.port, Impairment(delay_s=0.05, jitter_s=0.05, seed=1)):
        got = receive(hub, lambda g: all(len(decided(g, k)) >= 15 for k in (1, 2)))
    for sysid in (1, 2):  # late and maybe out of order, but none lost
        assert set(range(5)) <= {m.slot for m in decided(got, sysid)}


@pytest.mark.parametrize(
    "impairment, wait", [(None, MAX_WAIT_S), (Impairment(delay_s=60.0), IMPAIRED_WAIT_S)]
)
def test_while_a_link_holds_datagrams_back_the_loop_wakes_for_them(hub, impairment, wait):
    configs = [VehicleConfig(k, (20.0 * k, 0.0), telemetry_rate=0.1, lockstep=True) for k in (1, 2)]
    links = links_to(hub.port, configs, impairment)
    fleet = Fleet([Vehicle(c, 0.0) for c in configs], links, 0.0)
    fleet.keep_clocks(0.0)  # the first telemetry (held for a minute if impaired); next in 10 s
    assert fleet.wait(0.0) == wait
    for link in links:
        link.close()


def decided(got: list, sysid: int) -> list:
    """The decisions of one vehicle (its states but the PENDING ones)."""
    return [r.msg for r in states(got, sysid) if not r.msg.flags & StateFlag.PENDING]


@pytest.mark.parametrize(
    "args, problem",
    [
        (["--count=30", "--first-sysid=240"],
         "--count 30 from --first-sysid 240 runs past system id 250 (to 269)"),
        (["--count=251"], "--count 251 from --first-sysid 1 runs past system id 250 (to 251)"),
        (["--count=0"], "--count must be at least 1, got 0"),
        (["--count=2", "--first-sysid=0"], "--first-sysid must be in 1..250, got 0"),
        (["--count=3", "--start=1,2", "--start=3,4"], "--start given 2 times for 3 vehicles"),
        (["--count=3", "--connect=udpout:127.0.0.1:9", "--connect=udpout:127.0.0.1:9"],
         "--connect given 2 times for 3 vehicles"),
        (["--count=2", "--max-speed=30"],
         "--autopilot and --max-speed are a plain vehicle's (--plain)"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_naming_the_problem_and_status_2(args, problem, capsys):
    assert main(["vehicles", *args]) == 2
    assert capsys.readouterr().err == f"formation vehicles: error: {problem}\n"


@pytest.mark.parametrize("cpus", [1, 2, 4, 16, 64])
def test_the_launcher_spreads_2_to_250_vehicles_over_a_process_per_core_50_at_most(cpus):
    for n in range(2, 251):
        groups = spread(n, cpus=cpus)
        assert [k for g in groups for k in g] == list(range(1, n + 1))
        sizes = {len(g) for g in groups}
        assert max(sizes) <= MAX_PER_PROCESS and max(sizes) - min(sizes) <= 1
        # A process per core, unless one would hold more than 50: then as few as hold 50 each.
        if n <= MAX_PER_PROCESS * cpus:
            assert len(groups) == min(n, cpus)
        else:
            assert len(groups) == math.ceil(n / MAX_PER_PROCESS)


def test_the_launcher_spreads_at_most_per_process_vehicles_in_each():
    assert spread(10, per_process=3) == [range(1, 3), range(3, 6), range(6, 8), range(8, 11)]
    assert spread(4, per_process=1) == [range(k, k + 1) for k in range(1, 5)]
    assert spread(250, per_process=250) == [range(1, 251)]


def test_the_launcher_runs_one_kind_of_vehicle_in_each_process():
    groups = spread(6, cpus=2)
    assert by_kind(groups, 5) == [range(1, 4), range(4, 5), range(5, 7)]
    assert by_kind(groups, 4) == groups == by_kind(groups, 7) == by_kind(groups, 1)
    assert by_kind(spread(4, per_process=1), 3) == spread(4, per_process=1)


@pytest.mark.parametrize(
    "args, problem",
    [
        (["--vehicles=6", "--plain=7"], "--plain must be between 0 and the 6 vehicles, got 7"),
        (["--plain=-1"], "--plain must be between 0 and the 15 vehicles, got -1"),
        (
            ["--autopilot=px4"],
            "--autopilot, --max-speed and --boot-time are for plain vehicles (--plain K)",
        ),
        (["--plain=2", "--max-speed=0"], "--max-speed must be a finite m/s > 0, got 0.0"),
        (
            ["--sitl=copter:2"],
            "--sitl: unknown autopilot 'copter' (ardupilot or px4), in 'copter:2'",
        ),
        (["--sitl=px4:0"], "--sitl: px4 needs a count of at least 1 (e.g. px4:2)"),
        (
            ["--sitl=ardupilot:2", "--sitl-dir=/nowhere"],
            "--sitl-dir /nowhere: /nowhere/ardupilot/arducopter is not an executable ardupilot "
            "SITL binary",
        ),
    ],
)  # fmt: skip
def test_launch_refuses_bad_plain_vehicles_and_origins_in_one_line(args, problem, capsys, tmp_path):
    assert main(["launch", *args, f"--log={tmp_path / 'run.mcap'}"]) == 2
    assert capsys.readouterr().err == f"formation launch: error: {problem}\n"
    assert not (tmp_path / "run.mcap").exists()


@pytest.mark.parametrize(
    "origin, problem",
    [
        ("91,8", "latitude must be in [-90, 90], got 91.0"),
        ("47,181,400", "longitude must be in [-180, 180], got 181.0"),
    ],
)
def test_launch_refuses_an_origin_out_of_range_in_one_line(origin, problem, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:  # argparse's own error
        main(["launch", f"--origin={origin}", f"--log={tmp_path / 'run.mcap'}"])
    assert exit_.value.code == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line == f"formation launch: error: argument --origin: origin {problem} (see --help)"
    assert not (tmp_path / "run.mcap").exists()


@pytest.mark.parametrize(
    "args, problem",
    [
        (["--per-process=0"], "--per-process must be at least 1, got 0"),
        (
            ["--vehicles=251", "--networks=1"],
            "251 vehicles: 1 network(s) hold at most 250 (250 system ids each)",
        ),
        (["--vehicles=20", "--networks=17"], "--networks must be 1 to 16, got 17"),
    ],
)
def test_launch_refuses_what_it_cannot_spread_in_one_line(args, problem, capsys, tmp_path):
    assert main(["launch", *args, f"--log={tmp_path / 'run.mcap'}"]) == 2
    assert capsys.readouterr().err == f"formation launch: error: {problem}\n"
    assert not (tmp_path / "run.mcap").exists()  # refused before anything started


@pytest.mark.process
def test_a_fleet_process_that_dies_in_launch_is_reported_for_each_of_its_vehicles(spawn, tmp_path):
    scenario = tmp_path / "two.json"
    steps = [{"formation": "circle"}, {"formation": "line", "mode": "leader"}]
    scenario.write_text(json.dumps({"vehicles": 6, "area": 12000, "steps": steps}))
    launch = spawn(
        "launch", f"--scenario={scenario}", "--per-process=3", "--lost-after=1",
        "--slot-rate=10", "--json",
    )  # fmt: skip
    kids = vehicle_pids(launch.pid, 2)
    launch.stderr.wait(lambda line: "phase 1 (circle (center)) started" in line)
    command = Path(f"/proc/{kids[0]}/cmdline").read_bytes().decode().split("\0")
    first = int(next(a for a in command if a.startswith("--first-sysid=")).partition("=")[2])
    os.kill(kids[0], signal.SIGKILL)
    assert launch.wait(timeout=120) == 0, "\n".join(launch.stderr.lines)
    exited = [line for line in launch.stderr.lines if "process exited" in line]
    assert exited == [
        f"formation launch: vehicle {k} process exited with status -9"
        for k in range(first, first + 3)
    ]
    first_phase, *rest = json.loads(launch.stdout.lines[-1])["phases"]
    assert first_phase["interrupted"] and first_phase["vehicles"] == 6
    assert [p["vehicles"] for p in rest] == [3, 3] and all(p["reached"] for p in rest)
