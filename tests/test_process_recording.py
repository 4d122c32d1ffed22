"""A real ground-station process records its run: finished after SIGTERM, readable after SIGKILL."""

from __future__ import annotations

import signal
import time

import pytest
from harness import gcs_port, vehicle_args

from gcs.recording.reader import read_recording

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
    log = tmp_path / "run.mcap"
    gcs = fly_until_phase_started(spawn, log)
    time.sleep(1.5)  # traffic older than the kill by more than the writer's flush period
    killed_at_ns = time.time_ns()
    gcs.process.kill()
    gcs.wait()
    recording = read_recording(log)
    kinds = [event.kind for event in recording.events]
    assert kinds.count("vehicle_found") == 2 and "phase_started" in kinds
    assert recording.frames
    assert killed_at_ns - recording.end_ns < 1_000_000_000
