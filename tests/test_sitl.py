"""Real autopilots in the formation: ArduCopter and PX4 SITL instances, started by `formation
launch --sitl`, take off, fly the formation and land. This runs when FORMATION_ARDUPILOT_SITL and
FORMATION_PX4_SITL name the binaries (.ci/run sets them from ../shared/sitl), and is skipped,
with the reason, otherwise. It takes about three minutes: the autopilots refuse to arm for their
first 35-42 s."""

from __future__ import annotations

import json
import math
import os
import signal
import tempfile
from pathlib import Path

import pytest
from mcap.reader import make_reader
from test_recording import messages

from gcs.sitl import ENVIRONMENT
from protocol.geodetic import DEFAULT_ORIGIN, DEGREES_E7, MM, to_local

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.process,
    # Beside the flights (conftest.py), not after them: it mostly waits for the autopilots.
    pytest.mark.xdist_group("sitl"),
    pytest.mark.skipif(
        not all(os.environ.get(variable) for variable in ENVIRONMENT.values()),
        reason="no SITL autopilots: set FORMATION_ARDUPILOT_SITL and FORMATION_PX4_SITL to the "
        "arducopter and px4 binaries (docs/processes.md#real-autopilots)",
    ),
]

RUN_S = 300.0
"""Boot (up to 42 s), climb, three phases and the landing, on two loaded cores."""
SEPARATION_M = 1.0
"""Closer than this is a collision, as the station counts one (SimParams.collision_distance)."""


def scenario(tmp_path: Path, vehicles: int, steps: list[dict]) -> Path:
    """Formations of 40 m or so (the paper's density would make them 250 m across)."""
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps({"vehicles": vehicles, "area": 1600.0, "steps": steps}))
    return path


def flown_positions(log: Path, sysids: set[int]) -> dict[int, list[tuple[float, float, float]]]:
    """Each autopilot's own GLOBAL_POSITION_INT in the recording: (time s, x, y) in the
    station's plane, while it was at least 1 m above its home."""
    tracks: dict[int, list[tuple[float, float, float]]] = {s: [] for s in sysids}
    with log.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            if not channel.topic.endswith("/GLOBAL_POSITION_INT"):
                continue
            fix = json.loads(message.data)
            sysid = fix["header"]["system_id"]
            if sysid in sysids and fix["relative_alt"] / MM >= 1.0 and fix["lat"]:
                north, east, _ = to_local(
                    DEFAULT_ORIGIN, fix["lat"] / DEGREES_E7, fix["lon"] / DEGREES_E7
                )
                tracks[sysid].append((message.log_time / 1e9, float(north), float(east)))
    return tracks


def closest_approach(tracks: dict[int, list[tuple[float, float, float]]]) -> float:
    """The smallest distance between two autopilots at fixes within 0.1 s of each other."""
    closest = math.inf
    keys = sorted(tracks)
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            other = tracks[b]
            j = 0
            for t, x, y in tracks[a]:
                while j + 1 < len(other) and other[j + 1][0] <= t:
                    j += 1
                if other and abs(other[j][0] - t) <= 0.1:
                    closest = min(closest, math.dist((x, y), other[j][1:]))
    return closest


def sitl_processes() -> dict[int, list[str]]:
    """Every process running in a folder `formation launch --sitl` made: pid -> command line."""
    found = {}
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            folder = os.readlink(proc / "cwd")
            argv = (proc / "cmdline").read_bytes().decode().split("\0")
        except OSError:
            continue
        if f"{tempfile.gettempdir()}/formation-sitl-" in folder:
            found[int(proc.name)] = argv
    return found


def sysid_of(argv: list[str]) -> int | None:
    """The system id an ArduCopter SITL command line gives (--sysid N)."""
    return int(argv[argv.index("--sysid") + 1]) if "--sysid" in argv else None


def took_the_fence(log: Path, sysid: int) -> bool:
    """Whether the autopilot accepted the fence's upload (MISSION_ACK of mission_type FENCE) and
    said its last fence parameter set (ArduPilot's FENCE_ENABLE 1, PX4's ceiling of 60 m)."""
    decoded = {
        kind: [json.loads(m.data) for _, _, m in messages(log, [f"/mavlink/{sysid}/{kind}"])]
        for kind in ("MISSION_ACK", "PARAM_VALUE")
    }
    accepted = any(a["type"] == 0 and a["mission_type"] == 1 for a in decoded["MISSION_ACK"])
    last = {("FENCE_ENABLE", 1.0), ("GF_MAX_VER_DIST", 60.0)}
    return accepted and any(
        (v["param_id"], v["param_value"]) in last for v in decoded["PARAM_VALUE"]
    )


def sitl_folders() -> set[Path]:
    return set(Path(tempfile.gettempdir()).glob("formation-sitl-*"))


def test_arducopters_px4s_and_ours_take_off_fly_two_modes_lose_one_and_land(spawn, tmp_path):
    """Two ArduCopters, two PX4s and four of our vehicles take off, fly a leader-mode and a
    center-mode phase without collision (measured from the autopilots' own GLOBAL_POSITION_INT),
    then an ArduCopter killed in the third phase is lost and the others re-plan and reach it,
    and land. One flight for all of it: the autopilots' boot alone takes 42 s."""
    steps = [
        {"formation": "line", "mode": "leader", "leader": 0},
        {"formation": "circle", "mode": "center"},
        {"formation": "line", "mode": "center"},
    ]
    log = tmp_path / "run.mcap"
    fence = tmp_path / "fence.json"
    corners = [[0, -60], [400, -60], [400, 330], [0, 330], [0, -60]]
    fence.write_text(json.dumps({"polygon": corners, "max_altitude": 60}))
    folders = sitl_folders()
    launch = spawn(
        "launch",
        f"--scenario={scenario(tmp_path, 8, steps)}",
        "--sitl=ardupilot:2,px4:2",
        f"--fence={fence}",
        "--seed=4",
        "--json",
        f"--log={log}",
    )
    launch.stderr.wait(lambda line: "phase 3 (line (center)) started" in line, timeout=RUN_S)
    (victim,) = [pid for pid, argv in sitl_processes().items() if sysid_of(argv) == 6]
    os.kill(victim, signal.SIGKILL)
    assert launch.wait(timeout=RUN_S) == 0, "\n".join(launch.stderr.lines[-30:])
    progress = launch.stderr.lines
    for sysid, kind in ((5, "ardupilot"), (6, "ardupilot"), (7, "px4"), (8, "px4")):
        found = f"formation launch: vehicle {sysid} is a stock {kind} autopilot: hosting its rule"
        assert found in progress
        climb = f"formation launch: vehicle {sysid} ({kind}) waits for the climb to 10 m"
        assert any(line.startswith(climb) for line in progress)
    lost = [line for line in progress if " lost (silent " in line]
    assert len(lost) == 1 and lost[0].startswith("formation launch: vehicle 6 lost"), lost
    landed = "formation launch: 3 vehicle(s) landed and disarmed in "
    assert [line for line in progress if line.startswith(landed)], progress[-10:]
    phases = json.loads(launch.stdout.lines[-1])["phases"]
    names = [p["name"] for p in phases]
    assert names[:2] == ["line (leader)", "circle (center)"] and names[-1] == "line (center)"
    assert all(p["reached"] and p["collisions"] == 0 for p in phases[:2]), phases
    assert phases[-1]["vehicles"] == 7 and phases[-1]["reached"], phases
    tracks = flown_positions(log, {5, 6, 7, 8})
    assert all(len(track) > 50 for track in tracks.values()), {s: len(t) for s, t in tracks.items()}
    assert closest_approach(tracks) > SEPARATION_M
    assert all(took_the_fence(log, sysid) for sysid in (5, 6, 7, 8))
    assert not sitl_processes() and sitl_folders() == folders
