"""A swarm bigger than the machine: `formation launch` on its defaults while other processes
hog both cores. The station may slow its clock; it loses no vehicle, trips no vehicle's failsafe,
and reaches every phase."""

from __future__ import annotations

import json
import sys
import time

import pytest

# Not beside the real autopilots' flight (tests/test_sitl.py): its hogs would starve them.
pytestmark = [pytest.mark.process, pytest.mark.xdist_group("sitl")]

HOGS = 3
HOG_S = 30.0
HOG = [sys.executable, "-c", "while True: pass"]


def test_three_processes_hogging_both_cores_mid_phase_cost_250_vehicles_no_one(spawn, tmp_path):
    scenario = tmp_path / "one.json"
    steps = [{"formation": "circle"}]
    scenario.write_text(json.dumps({"vehicles": 250, "steps": steps}))
    launch = spawn("launch", f"--scenario={scenario}", "--seed=3", "--json", "--no-log")
    launch.stderr.wait(lambda line: "phase 1 (circle (center)) started" in line, timeout=180)
    time.sleep(3.0)
    hogs = [spawn(command=HOG) for _ in range(HOGS)]
    time.sleep(HOG_S)
    for hog in hogs:
        hog.kill()
    assert launch.wait(timeout=600) == 0, "\n".join(launch.stderr.lines[-30:])
    progress = launch.stderr.lines
    assert progress[0] == "formation launch: 250 vehicles: 6 slots/s, telemetry 2 Hz"
    assert not [line for line in progress if " lost" in line or "failsafe" in line]
    phases = json.loads(launch.stdout.lines[-1])["phases"]
    assert [p["name"] for p in phases] == ["circle (center)"]
    assert all(p["reached"] and not p["interrupted"] for p in phases), phases
