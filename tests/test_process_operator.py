"""The operator's commands to running stations: `formation ctl` (real TCP) to a `formation
launch` of own-rule and plain vehicles, and to a `formation gcs` flying vehicle processes whose
own reports say where they ended."""

from __future__ import annotations

import json
import re
import time

import numpy as np
import pytest
from harness import formation, until, vehicle_args

from protocol.mavlink import StateFlag
from vehicle_sim.paper import random_start
from vehicle_sim.params import RuleParams

pytestmark = pytest.mark.process
CONTROL = re.compile(r"control on (\S+) ")
PAUSED = StateFlag.PAUSED


def control_of(child) -> str:
    line = child.stderr.wait(lambda s: "control on" in s)
    return CONTROL.search(line)[1]


def ctl(address: str, *args: str) -> tuple[int, dict]:
    """`formation ctl --json ...`: its status and the station's reply."""
    done = formation("ctl", f"--control={address}", "--json", *args)
    return done.returncode, json.loads(done.stdout) if done.stdout else {"stderr": done.stderr}


def results_of(child) -> list[dict]:
    assert child.wait(timeout=180) == 0, "\n".join(child.stderr.lines[-20:])
    return json.loads(child.stdout.lines[-1])["phases"]


def said(child, text: str) -> None:
    child.stderr.wait(lambda line: text in line)


def test_ctl_holds_lands_stops_takes_off_and_brings_home_own_and_plain_vehicles(spawn, tmp_path):
    scenario = tmp_path / "two.json"
    steps = [{"formation": "line"}, {"formation": "circle"}]
    scenario.write_text(json.dumps({"vehicles": 6, "area": 8000, "steps": steps}))
    launch = spawn("launch", f"--scenario={scenario}", "--plain=2", "--boot-time=0",
                   "--altitude=2", "--slot-rate=10", "--control=127.0.0.1:0",
                   "--wait-for-operator", "--no-log", "--json")  # fmt: skip
    control = control_of(launch)
    said(launch, "vehicle 6 is a stock")
    until(lambda: ctl(control, "status")[1].get("vehicles") or None)
    status, reply = ctl(control, "start")
    assert status == 0 and reply["scenario"] == "flying"
    said(launch, "phase 1 (line (center)) started")
    status, reply = ctl(control, "hold")
    assert status == 0 and set(reply["results"]) == {"1", "2", "3", "4", "5", "6"}
    until(lambda: ctl(control, "status", "1")[1]["vehicles"][0]["flags"] & PAUSED or None)
    assert ctl(control, "resume")[0] == 0
    status, reply = ctl(control, "land", "2", "6")  # one of ours, one plain autopilot
    assert status == 0 and reply["results"] == {
        "2": {"result": "accepted"},
        "6": {"result": "accepted"},
    }
    assert ctl(control, "kill", "3")[0] == 2  # not confirmed: bad input
    status, reply = ctl(control, "kill", "3", "--confirm")
    assert status == 0 and reply["results"] == {"3": {"result": "accepted"}}
    said(launch, "planning again for 3 vehicles")  # without 2, 6 and 3: at once, or 3 after
    refused, reply = ctl(control, "hold", "3")
    assert refused == 1 and "motors stopped" in reply["results"]["3"]["reason"]
    assert ctl(control, "pause")[0] == 0  # the scenario waits after its step, for the return

    status, reply = ctl(control, "takeoff", "2", "6", "--altitude=3")  # they fly again
    assert status == 0 and set(reply["results"]) == {"2", "6"}, reply
    said(launch, "planning again for 5 vehicles")  # 2 and 6 admitted, together or one by one
    until(lambda: ctl(control, "status", "6")[1]["vehicles"][0]["altitude"] >= 2.4 or None)
    assert ctl(control, "return")[0] == 0
    phases = results_of(launch)
    assert phases[-1]["name"] == "return home" and phases[-1]["reached"]
    assert phases[-1]["vehicles"] == 5 and all(p["collisions"] == 0 for p in phases)
    assert any("5 vehicle(s) landed and disarmed" in line for line in launch.stderr.lines)


def test_the_paper_scenario_held_resumed_converted_and_brought_home(spawn):
    n, seed = 5, 2
    start = random_start(n, seed)
    gcs = spawn("gcs", "--listen=udpin:127.0.0.1:0", "--scenario=paper", f"--vehicles={n}",
                "--slot-rate=10", "--control=127.0.0.1:0", "--no-log", "--json")  # fmt: skip
    control = control_of(gcs)
    port = int(gcs.stderr.wait(lambda s: "listening on" in s).rsplit(":", 1)[1])
    vehicles = [
        spawn(
            *vehicle_args(
                k + 1,
                port,
                f"--start={start[k][0]},{start[k][1]}",
                "--slot-rate=10",
                f"--seed={seed}",
            )
        )  # fmt: skip
        for k in range(n)
    ]
    said(gcs, "phase 2 (circle (center)) started")
    assert ctl(control, "hold")[0] == 0

    def positions() -> list:
        return [v["position"] for v in ctl(control, "status")[1]["vehicles"]]

    until(lambda: all(v["flags"] & PAUSED for v in ctl(control, "status")[1]["vehicles"]) or None)
    time.sleep(0.5)  # five telemetry periods: the position reports caught up with the pause
    held = positions()
    time.sleep(1.0)  # held still for ten slots
    assert positions() == held
    assert ctl(control, "resume")[0] == 0
    status, reply = ctl(control, "convert", "circle", "--area=3000")
    assert status == 0, reply
    said(gcs, "circle (center)) reached")
    assert ctl(control, "return")[0] == 0
    phases = results_of(gcs)
    names = [p["name"] for p in phases]
    # The operator's circle interrupts the scenario's, which goes on after it until the return.
    assert names[:3] == ["square (leader)", "circle (center)", "circle (center)"]
    assert phases[1]["interrupted"] and phases[2]["reached"] and names[-1] == "return home"
    assert phases[-1]["reached"] and all(p["collisions"] == 0 for p in phases)
    ring = RuleParams().ring_width
    for k, vehicle in enumerate(vehicles):
        report = vehicle.report()  # where it really is, by its own account
        assert not report["armed"]
        assert np.hypot(*(np.array(report["position"]) - start[k])) <= ring


def test_ctl_names_groups_and_steers_the_scenario_pause_next_abort(spawn, tmp_path):
    scenario = tmp_path / "three.json"
    steps = [{"formation": "line"}, {"formation": "circle"}, {"formation": "line"}]
    scenario.write_text(json.dumps({"vehicles": 4, "area": 8000, "steps": steps}))
    launch = spawn("launch", f"--scenario={scenario}", "--group=front=1,2", "--slot-rate=10",
                   "--control=127.0.0.1:0", "--no-log", "--json")  # fmt: skip
    control = control_of(launch)
    status, reply = ctl(control, "group", "back", "3", "4")
    assert status == 0 and reply["group"] == {"back": [3, 4]}
    said(launch, "phase 1 (line (center)) started")
    status, reply = ctl(control, "pause")
    assert status == 0 and reply["scenario"] == "paused"
    said(launch, "phase 1 (line (center)) reached")
    status, reply = ctl(control, "hold", "back")
    assert status == 0 and set(reply["results"]) == {"3", "4"}
    time.sleep(1.0)  # ten slots: paused between steps, the next does not start
    assert not any("phase 2" in line for line in launch.stderr.lines)
    assert ctl(control, "hold", "rear")[0] == 2  # no such group: bad input
    status, reply = ctl(control, "resume")  # the held vehicles, and the scenario
    assert status == 0 and reply["scenario"] == "flying"
    said(launch, "phase 2 (circle (center)) started")
    status, reply = ctl(control, "next")
    assert status == 0 and reply["scenario"] == "flying"
    said(launch, "phase 3 (line (center)) started")
    status, reply = ctl(control, "abort")
    assert status == 0 and reply["scenario"] == "aborted"
    phases = results_of(launch)
    assert [p["name"] for p in phases] == ["line (center)", "circle (center)", "line (center)"]
    assert phases[0]["reached"] and phases[1]["interrupted"] and phases[2]["interrupted"]
    assert all(p["collisions"] == 0 for p in phases)
