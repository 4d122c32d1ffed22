"""Lockstep: the ground station and vehicle processes end exactly where the batch simulator
ends, with the same seed and parameters (the vehicles print their float64 positions). This is
the one process-level check of it: the vehicles are processes of their own and one `formation
vehicles` fleet process, all given the rule and seed on their command lines. In-process, a
station and threads of vehicles end where the batch ends in test_station.py, a fleet in one
thread in test_fleet.py, plain autopilots in test_station_hosted.py; through MAVProxy in
test_interop_mavproxy.py."""

from __future__ import annotations

import json

import numpy as np
import pytest
from harness import gcs_port, vehicle_args

from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.planning.scenario import paper_scenario
from vehicle_sim.paper import random_start
from vehicle_sim.params import RuleParams

pytestmark = pytest.mark.process


def assert_same_run(phases: list[dict], reports: list[dict], runs) -> None:
    """Final positions to 1e-9, slots and collisions exactly, figures up to float32 rounding."""
    final = np.array([report["position"] for report in reports])
    assert np.abs(final - runs[-1].trajectory[-1]).max() <= 1e-9
    assert [p["name"] for p in phases] == [run.report.name for run in runs]
    for phase, run in zip(phases, runs, strict=True):
        batch = run.report
        assert (phase["slots"], phase["reached"]) == (batch.slots, batch.reached)
        assert phase["collisions"] == batch.collisions
        assert phase["estimated_cost"] == pytest.approx(batch.estimated_cost, rel=1e-12)
        assert phase["practical_cost"] == pytest.approx(batch.practical_cost, rel=1e-5)
        assert phase["formation_bias"] == pytest.approx(batch.formation_bias, abs=1e-4)
        assert phase["min_separation"] == pytest.approx(batch.min_separation, abs=1e-3)
    assert {report["slot"] for report in reports} == {sum(p["slots"] for p in phases)}


def test_lockstep_processes_end_where_the_batch_simulator_ends(spawn):
    n, alone, seed, rule = 6, 3, 3, ["--sigma=1.5", "--u-max=4.5", "--latch"]
    gcs = spawn(
        "gcs", "--listen=udpin:127.0.0.1:0", f"--vehicles={n}", "--lockstep", "--json",
        "--events", *rule,
    )  # fmt: skip
    port = gcs_port(gcs)
    # No --start: vehicle K starts at point K of the seeded random start, as the batch does.
    vehicles = [
        spawn(*vehicle_args(k, port, "--lockstep", f"--seed={seed}", *rule))
        for k in range(1, alone + 1)
    ]
    fleet = spawn(
        "vehicles", f"--count={n - alone}", f"--first-sysid={alone + 1}",
        f"--connect=udpout:127.0.0.1:{port}", "--lockstep", f"--seed={seed}", *rule,
    )  # fmt: skip
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines)
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    reports = [v.report() for v in vehicles]
    assert fleet.stop() == 0, "\n".join(fleet.stderr.lines)
    reports += [json.loads(line) for line in fleet.stdout.lines]
    assert [r["sysid"] for r in reports] == list(range(1, n + 1))
    params = SimParams(RuleParams(sigma=1.5, u_max=4.5, latch=True))
    scenario = paper_scenario(n)  # as the GCS flies it: the paper's density for n
    runs = simulate_scenario(random_start(n, seed), scenario, params, seed)
    assert {run.phase.kind for run in runs} == {"leader", "center", "approach"}
    assert_same_run(phases, reports, runs)
    # The GCS found six systems, those of the fleet too, none missing a frame from its sequence
    # numbers.
    for k in range(1, n + 1):
        gcs.event("vehicle_found", vehicle=k)
    line = gcs.stderr.wait(lambda s: s.startswith("formation gcs: link "))
    assert json.loads(line.removeprefix("formation gcs: link "))["missing_frames"] == 0
