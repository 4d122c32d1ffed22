"""MAVProxy (a ground station and router we did not write) between our GCS and our vehicles:
it routes every frame, our dialect included, and lockstep still matches the batch simulator.

Topology: MAVProxy's master link goes to our GCS; each vehicle has its own MAVProxy output
(`--out udpin:...`), because a pymavlink udpin endpoint answers only the last peer it heard.
MAVProxy sends what the GCS sends to every output, so each vehicle also receives frames meant
for others: it ignores orders for other system ids, and the extra relayed states cannot change
a decision (they are beyond the sensing radius; docs/processes.md).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

import pytest
from harness import free_port, gcs_port, vehicle_args
from test_process_lockstep import assert_same_run

from gcs.batch_simulator import simulate_scenario
from gcs.scenario import PAPER
from vehicle_sim.paper import random_start

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")

pytestmark = [
    pytest.mark.process,
    pytest.mark.skipif(
        importlib.util.find_spec("MAVProxy") is None or not MAVPROXY.exists(),
        reason="MAVProxy is not installed (pip install MAVProxy)",
    ),
]


def test_lockstep_through_mavproxy_matches_the_batch_simulator(spawn, tmp_path):
    n = 4
    gcs = spawn("gcs", "--listen=udpin:127.0.0.1:0", f"--vehicles={n}", "--lockstep", "--json")
    outputs = [free_port() for _ in range(n)]
    mavproxy = spawn(
        command=[
            sys.executable,
            str(MAVPROXY),
            f"--master=udpout:127.0.0.1:{gcs_port(gcs)}",
            *[f"--out=udpin:127.0.0.1:{port}" for port in outputs],
            "--source-system=254",
            "--daemon",
            "--nowait",
            "--no-state",
        ],
        cwd=str(tmp_path),
    )
    vehicles = [
        spawn(*vehicle_args(k, port, "--lockstep")) for k, port in enumerate(outputs, start=1)
    ]
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines + mavproxy.stdout.lines)
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    reports = [vehicle.report() for vehicle in vehicles]
    runs = simulate_scenario(random_start(n, 0), dataclasses.replace(PAPER, vehicles=n))
    assert_same_run(phases, reports, runs)
    relayed = [r["link"]["rx_by_type"].get("FORMATION_STATE", 0) for r in reports]
    assert all(count > 0 for count in relayed)  # the dialect went through MAVProxy
    assert all(r["link"]["rx_dropped"] == 0 for r in reports)
