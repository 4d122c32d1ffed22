"""MAVProxy (a ground station and router we did not write) between our GCS and our vehicles:
it routes every frame, our dialect included, and lockstep still matches the batch simulator (the
exact check that nothing was lost or changed on the way); a mixed swarm (own-rule vehicles and
stock autopilots whose rule the GCS hosts) flies through it.

Topology: MAVProxy's master link goes to our GCS; each vehicle has its own MAVProxy output
(`--out udpin:...`), because a pymavlink udpin endpoint answers only the last peer it heard.
MAVProxy sends what the GCS sends to every output, so each vehicle also receives frames meant
for others: it ignores orders for other system ids, and the extra relayed states cannot change
a decision (they are beyond the sensing radius; docs/processes.md). The vehicles are processes
of their own or one `formation vehicles` process, whose vehicles MAVProxy cannot tell from
processes: each is a system of its own on a socket of its own.
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from harness import TIMEOUT_S, free_port, gcs_port, vehicle_args
from test_process_lockstep import assert_same_run

from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.planning.scenario import paper_scenario
from protocol.geodetic import DEFAULT_ORIGIN, to_local
from protocol.mavlink import GCS_SYSID, dialect
from vehicle_sim.paper import random_start

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")

pytestmark = [
    pytest.mark.process,
    pytest.mark.skipif(
        importlib.util.find_spec("MAVProxy") is None or not MAVPROXY.exists(),
        reason="MAVProxy is not installed (pip install MAVProxy)",
    ),
]


def mavproxy(spawn, tmp_path, *links: str, tlog: Path | None = None):
    """MAVProxy with these --master and --out links, as a daemon; with tlog, writing there its
    telemetry log (what it heard from the master and every output), else no log or state."""
    state = ["--no-state"] if tlog is None else [f"--logfile={tlog}"]
    return spawn(
        command=[
            sys.executable,
            str(MAVPROXY),
            *links,
            "--source-system=254",
            "--daemon",
            "--nowait",
            *state,
        ],
        cwd=str(tmp_path),
    )


def test_lockstep_through_mavproxy_matches_the_batch_simulator(spawn, tmp_path):
    """The vehicles are one fleet process, each on an output of its own (MAVProxy cannot tell
    them from processes: the next test); the mixed swarm's test has processes of their own."""
    n = 4
    gcs = spawn("gcs", "--listen=udpin:127.0.0.1:0", f"--vehicles={n}", "--lockstep", "--json")
    outputs = [free_port() for _ in range(n)]
    router = mavproxy(
        spawn,
        tmp_path,
        f"--master=udpout:127.0.0.1:{gcs_port(gcs)}",
        *[f"--out=udpin:127.0.0.1:{port}" for port in outputs],
    )
    connects = [f"--connect=udpout:127.0.0.1:{port}" for port in outputs]
    fleet = spawn("vehicles", f"--count={n}", *connects, "--lockstep")
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines + router.stdout.lines)
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    assert fleet.stop() == 0, "\n".join(fleet.stderr.lines)
    reports = [json.loads(line) for line in fleet.stdout.lines]
    assert [r["sysid"] for r in reports] == list(range(1, n + 1))
    runs = simulate_scenario(random_start(n, 0), paper_scenario(n))
    assert_same_run(phases, reports, runs)
    relayed = [r["link"]["rx_by_type"].get("FORMATION_STATE", 0) for r in reports]
    assert all(count > 0 for count in relayed)  # the dialect went through MAVProxy
    assert all(r["link"]["rx_dropped"] == 0 for r in reports)


def test_mavproxy_sees_every_vehicle_of_a_fleet_as_a_system_of_its_own(spawn, tmp_path):
    n, port = 5, free_port()
    router = mavproxy(spawn, tmp_path, f"--master=udpin:127.0.0.1:{port}")
    router.stdout.wait(lambda line: line.startswith("Connect udpin:"))
    fleet = spawn("vehicles", f"--count={n}", f"--connect=udpout:127.0.0.1:{port}")
    for k in range(1, n + 1):
        router.stdout.wait(lambda line, k=k: line == f"Detected vehicle {k}:1 on link 0", TIMEOUT_S)
    assert fleet.stop() == 0


def test_mavproxy_routes_a_mixed_swarm_that_flies_without_collision(spawn, tmp_path, monkeypatch):
    """The paper's scenario in real time: two own-rule vehicles in one fleet process, a stock PX4
    and a stock ArduPilot, each on an output of MAVProxy, whose master is the GCS; the GCS hosts
    the stock ones' rule through it."""
    n, seed = 4, 2
    gcs = spawn(
        "gcs", "--listen=udpin:127.0.0.1:0", f"--vehicles={n}", f"--seed={seed}", "--json",
        "--events", "--no-log", "--wait=60", "--altitude=2",
    )  # fmt: skip
    outputs = [free_port() for _ in range(n)]
    tlog = tmp_path / "mavproxy.tlog"
    router = mavproxy(
        spawn,
        tmp_path,
        f"--master=udpout:127.0.0.1:{gcs_port(gcs)}",
        *[f"--out=udpin:127.0.0.1:{port}" for port in outputs],
        tlog=tlog,
    )
    swarm = [f"--seed={seed}", f"--vehicles={n}"]
    connects = [f"--connect=udpout:127.0.0.1:{port}" for port in outputs[:2]]
    fleet = spawn("vehicles", "--count=2", *connects, *swarm)
    plain = ["--plain", "--max-speed=40", "--boot-time=0"]  # U_max x slot rate: 30 m/s
    stock = [
        spawn(*vehicle_args(3, outputs[2], *swarm, *plain, "--autopilot=px4")),
        spawn(*vehicle_args(4, outputs[3], *swarm, *plain, "--autopilot=ardupilot")),
    ]
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines + router.stdout.lines)
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    planned = simulate_scenario(random_start(n, seed), paper_scenario(n))
    assert [p["name"] for p in phases] == [run.report.name for run in planned]
    assert all(p["reached"] and p["collisions"] == 0 for p in phases), phases
    events = [json.loads(line) for line in gcs.stderr.lines if line.startswith("{")]
    found = {e["vehicle"] for e in events if e["event"] == "vehicle_found"}
    hosted = {(e["vehicle"], e["kind"]) for e in events if e["event"] == "vehicle_kind"}
    assert found == {1, 2, 3, 4} and hosted == {(3, "px4"), (4, "ardupilot")}
    assert fleet.stop() == 0, "\n".join(fleet.stderr.lines)
    reports = [json.loads(line) for line in fleet.stdout.lines]
    reports += [vehicle.report() for vehicle in stock]
    # What MAVProxy saw (its telemetry log): every system, of its kind, where it is, and the
    # setpoints of the hosted rule on their way to the stock autopilots.
    seen = mavproxy_log(tlog, monkeypatch)
    assert seen.autopilots == {
        1: dialect.MAV_AUTOPILOT_GENERIC,
        2: dialect.MAV_AUTOPILOT_GENERIC,
        3: dialect.MAV_AUTOPILOT_PX4,
        4: dialect.MAV_AUTOPILOT_ARDUPILOTMEGA,
    }
    for report in reports:
        north, east = seen.places[report["sysid"]]  # the last GLOBAL_POSITION_INT, at rest
        x, y = report["position"]
        assert math.hypot(north - x, east - y) < 0.05  # 1e-7 degrees are 1.1 cm
    assert seen.setpoints[3] > 10 and seen.setpoints[4] > 10


@dataclass
class Seen:
    """What a MAVProxy telemetry log holds: each vehicle's autopilot (its HEARTBEAT), its last
    GLOBAL_POSITION_INT as local north and east around the default origin, and the GCS's
    SET_POSITION_TARGET_LOCAL_NED by target system."""

    autopilots: dict[int, int] = field(default_factory=dict)
    places: dict[int, tuple[float, float]] = field(default_factory=dict)
    setpoints: Counter[int] = field(default_factory=Counter)


def mavproxy_log(tlog: Path, monkeypatch) -> Seen:
    from pymavlink import mavutil  # after protocol.mavlink, which makes it MAVLink 2

    monkeypatch.setattr(mavutil, "mavlink", dialect)  # what set_dialect does, for our dialect
    log = mavutil.mavlink_connection(str(tlog))
    seen = Seen()
    kinds = ["HEARTBEAT", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_GLOBAL_INT"]
    while (msg := log.recv_match(type=kinds)) is not None:
        kind, system = msg.get_type(), msg.get_srcSystem()
        if kind == "HEARTBEAT" and msg.type != dialect.MAV_TYPE_GCS:
            seen.autopilots[system] = msg.autopilot
        elif kind == "GLOBAL_POSITION_INT":
            north, east, _ = to_local(DEFAULT_ORIGIN, msg.lat / 1e7, msg.lon / 1e7)
            seen.places[system] = (float(north), float(east))
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT" and system == GCS_SYSID:
            seen.setpoints[msg.target_system] += 1
    log.close()
    return seen
