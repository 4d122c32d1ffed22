"""A mixed swarm of processes: `formation vehicle` (its own rule) and `formation vehicle --plain`
(a stock autopilot, whose rule the GCS hosts) fly a circle, then a line in leader mode."""

from __future__ import annotations

import json

import pytest
from harness import gcs_port, vehicle_args

pytestmark = pytest.mark.process


def test_a_mixed_swarm_of_processes_flies_a_circle_then_a_line_without_collision(spawn, tmp_path):
    n, seed = 4, 2
    steps = [
        {"formation": "circle", "mode": "center"},
        {"formation": "line", "mode": "leader", "leader": 0},
    ]
    scenario = tmp_path / "mixed.json"
    scenario.write_text(json.dumps({"vehicles": n, "area": 4000.0, "steps": steps}))
    gcs = spawn(
        "gcs",
        "--listen=udpin:127.0.0.1:0",
        f"--scenario={scenario}",
        f"--seed={seed}",
        "--json",
        "--events",
        "--no-log",
        "--wait=60",
        "--altitude=2",
    )
    port = gcs_port(gcs)
    # A plain vehicle's speed limit must reach U_max x slot rate: 5 m x 6 Hz = 30 m/s.
    plain = ["--plain", "--max-speed=40", "--boot-time=0"]
    kinds = {1: [], 2: plain, 3: [], 4: [*plain, "--autopilot=ardupilot"]}
    for sysid, extra in kinds.items():
        spawn(*vehicle_args(sysid, port, f"--seed={seed}", f"--vehicles={n}", *extra))
    assert gcs.wait(timeout=180) == 0, "\n".join(gcs.stderr.lines)
    phases = json.loads(gcs.stdout.lines[-1])["phases"]
    names = [p["name"] for p in phases]
    assert names[0].startswith("circle") and names[-1].startswith("line"), names
    assert all(p["reached"] and p["collisions"] == 0 for p in phases), phases
    hosted = [json.loads(line) for line in gcs.stderr.lines if '"vehicle_kind"' in line]
    assert {(e["vehicle"], e["kind"]) for e in hosted} == {(2, "px4"), (4, "ardupilot")}
