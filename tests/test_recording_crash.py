"""Crash safety: a real recording process (tests/recording_child.py) stopped by signals."""

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import NonSeekingReader, make_reader

from gcs.recording.reader import Recording, read_recording
from gcs.recording.wire import parse_entries

CHILD = Path(__file__).with_name("recording_child.py")

pytestmark = pytest.mark.process


class Child:
    """The recording process, in a session of its own (with its writer process)."""

    def __init__(self, path: Path) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(CHILD), str(path), "--period", "0.02"],
            stdout=subprocess.PIPE,
            start_new_session=True,
        )
        self._pending = b""

    def wait_for_slot(self, slot: int, timeout: float = 60.0) -> float:
        """Read its output until it reports slot; returns that slot's time."""
        deadline = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        while time.monotonic() < deadline:
            select.select([fd], [], [], 0.5)
            chunk = os.read(fd, 65536)
            assert chunk, f"the child ended early, status {self.proc.poll()}"
            *lines, self._pending = (self._pending + chunk).split(b"\n")
            for line in lines:
                words = line.split()
                if words[:2] == [b"slot", str(slot).encode()]:
                    return float(words[2])
        raise AssertionError(f"no slot {slot} within {timeout} s")

    def writer_pid(self) -> int:
        """The recorder's writer process: the child's child."""
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == self.proc.pid:
                return int(stat.parent.name)
        raise AssertionError("no writer process")

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait(30)
        self.proc.stdout.close()


@pytest.fixture
def child(tmp_path: Path):
    started: list[Child] = []

    def start() -> Child:
        started.append(Child(tmp_path / "run.mcap"))
        return started[-1]

    yield start
    for c in started:
        c.stop()


def gone(pid: int, timeout: float = 30.0) -> bool:
    """Whether pid ends (or is a zombie) within timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (FileNotFoundError, ProcessLookupError):
            return True
        if state in ("Z", "X"):
            return True
        time.sleep(0.02)
    return False


def slots_recorded(recording: Recording) -> int:
    return len(recording.scenes)


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_sigterm_or_sigint_to_the_process_group_finish_and_index_the_file(
    child, tmp_path: Path, signum: int, status: int
) -> None:
    gcs = child()
    gcs.wait_for_slot(10)
    os.killpg(gcs.proc.pid, signum)  # as a launcher or a Ctrl-C would
    assert gcs.proc.wait(30) == status
    with open(tmp_path / "run.mcap", "rb") as file:
        summary = make_reader(file).get_summary()
    assert summary is not None and summary.chunk_indexes
    assert summary.statistics.message_count > 0
    recording = read_recording(tmp_path / "run.mcap")
    assert recording.finished and not recording.problems
    assert slots_recorded(recording) >= 11


def test_sigkill_of_the_gcs_alone_still_leaves_a_finished_file(child, tmp_path: Path) -> None:
    gcs = child()
    reported = gcs.wait_for_slot(15)
    writer = gcs.writer_pid()
    gcs.proc.kill()
    gcs.proc.wait(30)
    assert gone(writer), "the writer did not end after its input did"
    recording = read_recording(tmp_path / "run.mcap")
    assert recording.finished and not recording.problems
    assert recording.scenes[-1].time_ns / 1e9 >= reported - 0.5


def test_sigkill_of_gcs_and_writer_loses_at_most_the_last_second(child, tmp_path: Path) -> None:
    gcs = child()
    reported = gcs.wait_for_slot(60)
    writer = gcs.writer_pid()
    os.kill(writer, signal.SIGKILL)
    os.killpg(gcs.proc.pid, signal.SIGKILL)
    gcs.proc.wait(30)
    assert gone(writer)
    recording = read_recording(tmp_path / "run.mcap")
    assert not recording.finished
    assert "not finished" in recording.problems[0]
    assert recording.scenes[-1].time_ns / 1e9 >= reported - 1.0
    assert len(recording.frames) > 60 * 4
    # the mcap package reads the same messages, up to where the file stops
    read: list = []
    with open(tmp_path / "run.mcap", "rb") as file:
        try:
            for _, _, message in NonSeekingReader(file).iter_messages(
                topics=["/mavlink/raw"], log_time_order=False
            ):
                read += parse_entries(message.data, {})
        except Exception:  # the end of an unfinished file
            pass
    assert read == recording.frames
