"""A real ground-station process records its run: finished after SIGTERM, readable after
SIGKILL; each vehicle located around the station's origin."""

from __future__ import annotations

import json
import math
import signal

import pytest
from harness import gcs_port, until, vehicle_args
from test_recording import messages

from gcs.recording.channels import location_topic
from gcs.recording.reader import Recording, read_recording
from gcs.recording.summary import summary
from protocol.errors import InputError
from protocol.geodetic import Origin, to_local
from vehicle_sim.firmware import PX4_LAND

pytestmark = pytest.mark.process


def fly_until_phase_started(spawn, log):
    """A GCS recording to `log` with two vehicles, once its first phase has started."""
    gcs = spawn(
        "gcs", "--listen=udpin:127.0.0.1:0", "--events", "--vehicles=2", "--formation=line",
        f"--log={log}", "--slot-rate=2",
    )  # fmt: skip
    port = gcs_port(gcs)
    for sysid in (1, 2):
        spawn(*vehicle_args(sysid, port, "--slot-rate=2"))
    gcs.event("phase_started")
    return gcs


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stopped_gcs_leaves_a_finished_recording(spawn, tmp_path, signum):
    log = tmp_path / "run.mcap"
    gcs = fly_until_phase_started(spawn, log)
    gcs.process.send_signal(signum)
    gcs.wait()
    recording = read_recording(log)
    assert recording.finished and not recording.problems
    kinds = [event.kind for event in recording.events]
    assert kinds.count("vehicle_found") == 2 and "phase_started" in kinds
    assert {frame.peer[0] for frame in recording.frames} == {"127.0.0.1"}
    assert recording.metadata


def test_a_killed_gcs_leaves_all_but_its_last_moments(spawn, tmp_path):
    """Killed alone, the GCS loses only what it had not yet piped to its writer: the writer
    keeps what it had written and finishes the file with the rest."""
    log = tmp_path / "run.mcap"
    gcs = fly_until_phase_started(spawn, log)
    written = until(lambda: flight_on_disk(log))
    gcs.process.kill()
    gcs.wait()
    recording = until(lambda: finished(log))
    kinds = [event.kind for event in recording.events]
    assert kinds.count("vehicle_found") == 2 and "phase_started" in kinds
    assert recording.frames[: len(written.frames)] == written.frames
    assert recording.end_ns >= written.end_ns


def flight_on_disk(log) -> Recording | None:
    """The recording as its writer has written it so far, once it holds frames of the flight."""
    try:
        recording = read_recording(log)
    except InputError:  # not there yet, or not yet as long as MCAP's magic
        return None
    started = [e.time_ns for e in recording.events if e.kind == "phase_started"]
    flown = started and any(frame.time_ns > started[0] for frame in recording.frames)
    return recording if flown else None


def finished(log) -> Recording | None:
    recording = read_recording(log)
    return recording if recording.finished else None


def test_the_scene_gives_every_vehicle_a_location_fix_around_the_stations_origin(spawn, tmp_path):
    """Own-rule vehicles and a stock autopilot on one origin: each vehicle's LocationFix is the
    position the station knew (to 1e-6 m), and where the vehicle's own GPS says it is."""
    log, origin, where = tmp_path / "run.mcap", Origin(-33.9, 18.4, 12.0), "--origin=-33.9,18.4,12"
    gcs = spawn(
        "gcs", "--listen=udpin:127.0.0.1:0", "--vehicles=3", "--formation=line", where,
        f"--log={log}", "--json", "--altitude=2",
    )  # fmt: skip
    port = gcs_port(gcs)
    for sysid, kind in ((1, []), (2, []), (3, ["--plain", "--max-speed=40", "--boot-time=0"])):
        spawn(*vehicle_args(sysid, port, "--vehicles=3", where, *kind))
    assert gcs.wait(timeout=120) == 0, "\n".join(gcs.stderr.lines)
    recording = read_recording(log)
    assert recording.origin == origin
    known = {
        (location_topic(s), scene.time_ns): (*p, scene.altitudes[s]) for scene in recording.scenes
        for s, p in scene.positions.items()
    }  # fmt: skip
    fixes = messages(log, [location_topic(s) for s in (1, 2, 3, 4)])
    assert {channel.topic for _, channel, _ in fixes} == {location_topic(s) for s in (1, 2, 3)}
    assert len(fixes) == len(known)  # one per vehicle per scene
    for _, channel, message in fixes:
        fix = json.loads(message.data)
        north, east, _ = to_local(origin, fix["latitude"], fix["longitude"])
        x, y, altitude = known[channel.topic, message.log_time]
        assert math.hypot(north - x, east - y) < 1e-6 and math.hypot(north, east) < 1000.0
        assert fix["altitude"] == pytest.approx(origin.altitude + altitude, abs=1e-3)
        assert altitude == pytest.approx(2.0, abs=0.3)  # each flies at --altitude
    for s in (1, 2, 3):
        fix = json.loads(messages(log, [location_topic(s)])[-1][2].data)
        said = json.loads(messages(log, [f"/mavlink/{s}/GLOBAL_POSITION_INT"])[-1][2].data)
        north, east, _ = to_local(origin, said["lat"] / 1e7, said["lon"] / 1e7)
        x, y, _ = to_local(origin, fix["latitude"], fix["longitude"])
        # At rest once the run is over; GLOBAL_POSITION_INT's 1e-7 degrees are 1.1 cm.
        assert math.hypot(north - x, east - y) < 0.1
    table = summary(recording, [])
    rows = {
        r.split()[0]: r.split()
        for r in table.splitlines()
        if r.split()[:1] in [["1"], ["2"], ["3"]]
    }
    # Ours hover where the run left them; the stock one was landed at the end (PX4's LAND).
    assert [rows[s][1:4] for s in "12"] == [["generic", "0", "yes"]] * 2
    assert rows["3"][1:4] == ["px4", str(PX4_LAND), "no"]
    for s, altitude in (("1", 2.0), ("2", 2.0), ("3", 0.0)):  # charged, every frame heard
        assert float(rows[s][4]) == pytest.approx(altitude, abs=0.3) and int(rows[s][5]) > 90
        assert rows[s][9] == "0"
