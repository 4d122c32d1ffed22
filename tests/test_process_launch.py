"""`formation launch`: a whole scenario with real processes, its outputs, and that every child
it started is stopped, also on Ctrl-C and when a child dies; a mixed swarm and one of plain
autopilots only, around a given origin."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import pytest
from harness import TIMEOUT_S

from gcs.commands.results import COLUMNS
from gcs.evaluation.report import REPORT_NAMES
from gcs.launcher import by_kind, spread
from gcs.recording.reader import read_recording
from protocol.geodetic import DEGREES_E7, Origin, to_local
from protocol.mavlink import dialect

PHASE_KEYS = {"name", "wall_s", "vehicles", "interrupted", *REPORT_NAMES}

pytestmark = pytest.mark.process


def children_of(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(p) for p in path.read_text().split()] if path.exists() else []


def wait_children(pid: int, count: int) -> list[int]:
    """The launcher's children, once all `count` are there."""
    deadline = time.monotonic() + TIMEOUT_S
    while len(kids := children_of(pid)) < count:
        assert time.monotonic() < deadline, f"only {kids} started"
        time.sleep(0.05)
    return kids


def gone(pid: int) -> bool:
    """Exited and reaped (no /proc entry), or a zombie no one waits for."""
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().split()[2] == "Z"
    except FileNotFoundError:
        return True


def assert_all_gone(pids: list[int]) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not all(gone(pid) for pid in pids):
        assert time.monotonic() < deadline, [pid for pid in pids if not gone(pid)]
        time.sleep(0.05)


def test_the_paper_scenario_with_seven_vehicles_in_real_time(spawn, tmp_path):
    launch = spawn("launch", "--vehicles=7", "--slot-rate=20", "--json")
    assert launch.wait(timeout=180) == 0, "\n".join(launch.stderr.lines)
    result = json.loads(launch.stdout.lines[-1])
    assert set(result) == {"phases", "log"}
    phases = result["phases"]
    recording = read_recording(tmp_path / result["log"])
    assert recording.finished and not recording.problems
    finished = [e.data for e in recording.events if e.kind == "phase_finished"]
    assert [e["name"] for e in finished] == [p["name"] for p in phases]
    assert len(recording.frames) > 1000 and recording.scenes
    assert [p["name"] for p in phases] == [
        "square (leader)",
        "circle (center)",
        "triangle (center)",
        "approach",
        "circle (center)",
    ]
    for phase in phases:
        assert set(phase) == PHASE_KEYS
        assert phase["reached"] and phase["collisions"] == 0 and phase["wall_s"] > 0
        assert phase["formation_bias"] < 2 * 2 * 300 / 128  # within about two rings
    # Leader mode follows the star: the goals stay put, so the flight costs about the estimate.
    assert phases[0]["practical_cost"] < 1.2 * phases[0]["estimated_cost"]


def test_a_scenario_file_in_lockstep_with_signing_prints_a_table(spawn, tmp_path):
    scenario = tmp_path / "two.json"
    steps = [{"formation": "circle"}, {"formation": "line", "mode": "leader"}]
    scenario.write_text(json.dumps({"vehicles": 4, "area": 10000, "steps": steps}))
    launch = spawn("launch", f"--scenario={scenario}", "--lockstep", f"--signing-key={'ab' * 32}")
    assert launch.wait() == 0, "\n".join(launch.stderr.lines)
    header, rule, *rows = launch.stdout.lines
    assert header.split() == ["phase", *COLUMNS]
    assert [row.split()[0] for row in rows] == ["circle", "line"]
    assert all(row.split()[-2] == "True" for row in rows)
    progress = [line for line in launch.stderr.lines if line.startswith("formation launch: ")]
    assert sum("found" in line for line in progress) == 4
    assert any(
        line.startswith("formation launch: phase 2 (line (leader)) reached") for line in progress
    )


def test_ctrl_c_stops_every_vehicle_it_started(spawn):
    launch = spawn("launch", "--vehicles=4", "--per-process=1")
    kids = wait_children(launch.pid, 4)
    launch.process.send_signal(signal.SIGINT)
    assert launch.wait() == 130
    assert_all_gone(kids)


def vehicle_pids(pid: int, count: int) -> list[int]:
    """The launcher's vehicle children (not its recorder), once all `count` are there."""
    deadline = time.monotonic() + TIMEOUT_S
    while True:
        kids = children_of(pid)
        # By the command run: a child not yet past exec still shows the launcher's (--vehicles=).
        vehicles = [k for k in kids if {"vehicle", "vehicles"} & set(command_line(k))]
        if len(vehicles) == count:
            return vehicles
        assert time.monotonic() < deadline, f"only {kids} started"
        time.sleep(0.05)


def test_a_vehicle_that_dies_is_reported_and_the_others_finish_without_it(spawn, tmp_path):
    scenario = tmp_path / "two.json"
    steps = [{"formation": "circle"}, {"formation": "line", "mode": "leader"}]
    scenario.write_text(json.dumps({"vehicles": 5, "area": 10000, "steps": steps}))
    launch = spawn(
        "launch", f"--scenario={scenario}", "--per-process=1", "--lost-after=1", "--slot-rate=10",
        "--json",
    )  # fmt: skip
    kids = vehicle_pids(launch.pid, 5)
    launch.stderr.wait(lambda line: "phase 1 (circle (center)) started" in line)
    os.kill(kids[1], signal.SIGKILL)
    assert launch.wait(timeout=120) == 0, "\n".join(launch.stderr.lines)
    died = re.compile(r"formation launch: vehicle \d process exited with status -9")
    assert any(died.match(line) for line in launch.stderr.lines)
    result = json.loads(launch.stdout.lines[-1])
    first, *rest = result["phases"]
    assert first["interrupted"] and first["vehicles"] == 5
    assert [p["vehicles"] for p in rest] == [4, 4] and all(p["reached"] for p in rest)
    assert all(p["collisions"] == 0 for p in result["phases"])
    events = read_recording(tmp_path / result["log"]).events
    kinds = [e.kind for e in events]
    assert kinds.index("vehicle_exited") < kinds.index("vehicle_lost") < kinds.index("replanned")
    replanned = next(e for e in events if e.kind == "replanned")
    assert replanned.data["vehicles"] == 4 and replanned.data["after_s"] < 1.0
    assert_all_gone(kids)
    plot = tmp_path / "faults.png"
    replay = spawn("replay", tmp_path / result["log"], f"--plot={plot}")
    assert replay.wait() == 0, "\n".join(replay.stderr.lines)
    out = replay.stdout.lines
    start = next(i for i, line in enumerate(out) if line.startswith("faults: "))
    rows = [line.split() for line in out[start + 3 : start + 1 + int(out[start].split()[1]) + 2]]
    assert [row[1] for row in rows][:3] == ["vehicle_exited", "vehicle_lost", "replanned"]
    assert any(line.startswith("link counters: ") for line in replay.stdout.lines)
    assert plot.stat().st_size > 0


def command_line(pid: int) -> list[str]:
    return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")


def test_a_mixed_swarm_two_of_six_plain_flies_the_paper_scenario_without_collision(spawn, tmp_path):
    launch = spawn(
        "launch",
        "--vehicles=6",
        "--plain=2",
        "--boot-time=0",
        "--altitude=2",
        "--slot-rate=10",
        "--json",
    )
    groups = by_kind(spread(6), 5)
    commands = [command_line(pid) for pid in vehicle_pids(launch.pid, len(groups))]
    plain = sorted(
        int(a.partition("=")[2]) for c in commands if "--plain" in c for a in c
        if a.startswith("--first-sysid=")
    )  # fmt: skip
    assert plain == [g.start for g in groups if g.start >= 5]
    assert launch.wait(timeout=180) == 0, "\n".join(launch.stderr.lines)
    result = json.loads(launch.stdout.lines[-1])
    assert [p["name"] for p in result["phases"]] == [
        "square (leader)",
        "circle (center)",
        "triangle (center)",
        "approach",
        "circle (center)",
    ]
    for phase in result["phases"]:
        assert set(phase) == PHASE_KEYS and phase["vehicles"] == 6
        assert phase["reached"] and phase["collisions"] == 0, phase
    events = read_recording(tmp_path / result["log"]).events
    kinds = {e.data["vehicle"]: e.data["kind"] for e in events if e.kind == "vehicle_kind"}
    assert kinds == {5: "px4", 6: "px4"}
    hosting = [line for line in launch.stderr.lines if "hosting its rule" in line]
    assert hosting == [
        f"formation launch: vehicle {k} is a stock px4 autopilot: hosting its rule" for k in (5, 6)
    ]


def received(frames: list, kind: str) -> list:
    """The messages of this type the station received, in order."""
    messages = []
    for frame in frames:
        if not frame.tx and not frame.dropped:
            msg = dialect.MAVLink(None).parse_char(frame.data)
            if msg is not None and msg.get_type() == kind:
                messages.append(msg)
    return messages


def test_plain_vehicles_only_fly_a_scenario_around_the_origin_given(spawn, tmp_path):
    scenario = tmp_path / "two.json"
    steps = [{"formation": "circle"}, {"formation": "line", "mode": "leader"}]
    scenario.write_text(json.dumps({"vehicles": 4, "area": 10000, "steps": steps}))
    cape_town = Origin(-33.9, 18.4, 12.0)
    launch = spawn(
        "launch", f"--scenario={scenario}", "--plain=4", "--autopilot=ardupilot", "--boot-time=0",
        "--altitude=2", "--origin=-33.9,18.4,12", "--json",
    )  # fmt: skip
    assert launch.wait(timeout=180) == 0, "\n".join(launch.stderr.lines)
    result = json.loads(launch.stdout.lines[-1])
    assert [p["name"] for p in result["phases"]] == ["circle (center)", "line (leader)"]
    assert all(p["reached"] and p["collisions"] == 0 for p in result["phases"])
    recording = read_recording(tmp_path / result["log"])
    kinds = {
        e.data["vehicle"]: e.data["kind"] for e in recording.events if e.kind == "vehicle_kind"
    }
    assert kinds == dict.fromkeys(range(1, 5), "ardupilot")
    # Each GLOBAL_POSITION_INT is its LOCAL_POSITION_NED (sent just before) around Cape Town.
    local = {m.get_srcSystem(): m for m in received(recording.frames, "LOCAL_POSITION_NED")}
    last = {m.get_srcSystem(): m for m in received(recording.frames, "GLOBAL_POSITION_INT")}
    assert sorted(last) == [1, 2, 3, 4]
    for sysid, fix in last.items():
        north, east, _ = to_local(cape_town, fix.lat / DEGREES_E7, fix.lon / DEGREES_E7)
        assert abs(north - local[sysid].x) < 0.05 and abs(east - local[sysid].y) < 0.05
        assert fix.alt == 12_000


def test_a_mixed_swarm_over_two_networks_flies_the_paper_scenario(spawn, tmp_path):
    launch = spawn(
        "launch", "--vehicles=8", "--networks=2", "--plain=2", "--boot-time=0", "--altitude=2",
        "--slot-rate=12", "--json",
    )  # fmt: skip
    assert launch.wait(timeout=240) == 0, "\n".join(launch.stderr.lines)
    result = json.loads(launch.stdout.lines[-1])
    phases = result["phases"]
    assert len(phases) == 5
    assert all(p["reached"] and p["collisions"] == 0 and p["vehicles"] == 8 for p in phases)
    recording = read_recording(tmp_path / result["log"])
    found = sorted(e.data["vehicle"] for e in recording.events if e.kind == "vehicle_found")
    assert found == [1, 2, 3, 4, 257, 258, 259, 260]
    hosted = sorted(e.data["vehicle"] for e in recording.events if e.kind == "vehicle_kind")
    assert hosted == [259, 260]  # the last two of the swarm, in the second network
    lines = "\n".join(launch.stderr.lines)
    assert "vehicle 1:3 is a stock px4 autopilot" in lines
