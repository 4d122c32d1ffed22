"""Lockstep: the ground station and vehicle processes end exactly where the batch simulator
ends, with the same seed and parameters (the vehicles print their float64 positions)."""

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
    n, seed, rule = 6, 3, ["--sigma=1.5", "--u-max=4.5", "--latch"]
    gcs = spawn(
        "gcs", "--listen=udpin:127.0.0.1:0", f"--vehicles={n}", "--lockstep", "--json", *rule
    )
    port = gcs_port(gcs)
    # No --start: vehicle K starts at point K of the seeded random start, as the batch does.
    vehicles = [
        spawn(*vehicle_args(k, port, "--lockstep", f"--seed={seed}", *rule))
        for k in range(1, n + 1)
    ]
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines)
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    params = SimParams(RuleParams(sigma=1.5, u_max=4.5, latch=True))
    scenario = paper_scenario(n)  # as the GCS flies it: the paper's density for n
    runs = simulate_scenario(random_start(n, seed), scenario, params, seed)
    assert {run.phase.kind for run in runs} == {"leader", "center", "approach"}
    assert_same_run(phases, [v.report() for v in vehicles], runs)
