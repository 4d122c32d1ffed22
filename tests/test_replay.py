"""`formation replay` on a real recording (made by tests/recording_child.py, a child process with
its recorder's writer), as a child process and in this one."""

import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from PIL import Image
from test_live import recorded, served, served_at

from gcs.cli import main
from gcs.live.client import FoxgloveClient
from gcs.recording import export
from gcs.recording.reader import read_recording
from gcs.recording.summary import frame_type
from gcs.recording.wire import RAW_TOPIC, parse_entries
from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect

pytestmark = pytest.mark.process  # the recording is made by child processes

CHILD = Path(__file__).with_name("recording_child.py")
VEHICLES = 4
SLOTS = 45


def formation(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """`formation replay ARGS` as a child process."""
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", "replay", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def replay(capsys):
    """`formation replay ARGS` in this process (the same main, without the start-up time)."""

    def run(*args: str) -> subprocess.CompletedProcess:
        try:
            status = main(["replay", *args])
        except SystemExit as exit_:  # argparse's errors
            status = exit_.code
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, status, out, err)

    return run


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "run.mcap"
    command = [sys.executable, str(CHILD), str(path), "--slots", str(SLOTS), "--period", "0.05"]
    subprocess.run(command, check=True, capture_output=True, timeout=120)
    return path


def test_the_summary_names_duration_vehicles_phases_and_frames(recording: Path) -> None:
    result = formation(str(recording))
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert f"recording: {recording} (finished)" in out
    assert "duration" in out and "seed: 7" in out and "pymavlink 2.4.50" in out
    assert f"vehicles: {VEHICLES}" in out
    assert "phases: 3" in out
    phase_lines = [line.split() for line in out.splitlines() if line.split()[:1] == ["form"]]
    assert len(phase_lines) == 1 and phase_lines[0][3:5] == ["200", "240"]  # estimated, practical
    states = next(line.split() for line in out.splitlines() if "FORMATION_STATE" in line)
    assert states[1] == str(VEHICLES * SLOTS)  # received; sent counts the relays
    assert "refused 1)" in out and "refused frames:" in out
    assert "events: vehicle_found 4" in out


def test_a_window_limits_the_summary(replay, recording: Path) -> None:
    whole = read_recording(recording)
    half = f"{whole.duration_s / 2:.3g}"
    result = replay(str(recording), "--from", half)
    assert result.returncode == 0, result.stderr
    assert f"window: {half} s to end" in result.stdout
    assert "phases: 2" in result.stdout  # those overlapping the window: form, then approach
    states = next(line.split() for line in result.stdout.splitlines() if "FORMATION_STATE" in line)
    assert 0 < int(states[1]) < VEHICLES * SLOTS


def test_plot_and_animation(replay, recording: Path, tmp_path: Path) -> None:
    png, gif = tmp_path / "trajectories.png", tmp_path / "swarm.gif"
    result = replay(str(recording), "--plot", str(png), "--animate", str(gif), "--to", "0.3")
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(gif) as image:
        frames = image.n_frames
    assert f"wrote {gif} ({frames} frames)" in result.stdout
    assert 5 <= frames < SLOTS


@pytest.mark.skipif(shutil.which("ffmpeg") is not None, reason="ffmpeg is installed")
def test_an_mp4_without_ffmpeg_is_refused_in_one_line(
    replay, recording: Path, tmp_path: Path
) -> None:
    result = replay(str(recording), "--animate", str(tmp_path / "swarm.mp4"))
    assert result.returncode == 2
    assert (
        result.stderr
        == "formation replay: error: an .mp4 needs ffmpeg, which is not installed: use a .gif\n"
    )


def test_the_tlog_reads_back_with_pymavlink(
    replay, recording: Path, tmp_path: Path, monkeypatch
) -> None:
    tlog = tmp_path / "run.tlog"
    result = replay(str(recording), "--tlog", str(tlog))
    assert result.returncode == 0, result.stderr
    expected = export.originals(read_recording(recording).frames)
    assert f"wrote {tlog} ({len(expected)} frames)" in result.stdout
    from pymavlink import mavutil  # after protocol.mavlink, which makes it MAVLink 2

    monkeypatch.setattr(mavutil, "mavlink", dialect)  # what set_dialect does, for our dialect
    log = mavutil.mavlink_connection(str(tlog))
    got = []
    while (msg := log.recv_msg()) is not None:
        got.append((msg._timestamp, msg.get_type(), bytes(msg.get_msgbuf())))
    log.close()
    assert [(t, data) for _, t, data in got] == [(frame_type(f.data), f.data) for f in expected]
    assert [round(t, 6) for t, _, _ in got] == [f.time_ns // 1000 / 1e6 for f in expected]
    assert {"HEARTBEAT", "FORMATION_STATE", "FORMATION_TICK", "FORMATION_FOLLOW"} <= {
        t for _, t, _ in got
    }


def test_udp_resends_the_traffic_with_its_timing(recording: Path) -> None:
    expected = b"".join(
        d for _, d in export.datagrams(export.originals(read_recording(recording).frames))
    )
    span = read_recording(recording).duration_s
    speed = 4.0
    with Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID) as ear:
        frames: list[bytes] = []
        ear.on_frame = lambda direction, time_s, peer, raw, msg: frames.append(raw)
        address = f"udpout:127.0.0.1:{ear.port}"
        sender = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "gcs.cli",
                "replay",
                str(recording),
                "--udp",
                address,
                "--speed",
                str(speed),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        first = None
        deadline = time.monotonic() + 60
        while sum(map(len, frames)) < len(expected) and time.monotonic() < deadline:
            if ear.poll(0.1) and first is None:
                first = time.monotonic()
        elapsed = time.monotonic() - first
        _, err = sender.communicate(timeout=60)
    assert sender.returncode == 0, err
    assert b"".join(frames) == expected
    assert elapsed >= 0.8 * span / speed


def test_a_truncated_file_plays_what_it_holds(replay, recording: Path, tmp_path: Path) -> None:
    data = recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    result = replay(str(cut), "--tlog", str(tmp_path / "cut.tlog"))
    assert result.returncode == 0, result.stderr
    assert "warning:" in result.stderr and "not finished" in result.stderr
    assert f"recording: {cut} (not finished)" in result.stdout
    partial, whole = read_recording(cut), read_recording(recording)
    assert 0 < len(partial.frames) < len(whole.frames)
    assert partial.frames == whole.frames[: len(partial.frames)]


def test_a_damaged_chunk_is_skipped_and_the_rest_read(
    replay, recording: Path, tmp_path: Path
) -> None:
    with open(recording, "rb") as file:
        chunks = make_reader(file).get_summary().chunk_indexes
    assert len(chunks) >= 3
    data = bytearray(recording.read_bytes())
    middle = chunks[1].chunk_start_offset + chunks[1].chunk_length // 2
    data[middle : middle + 16] = bytes(16)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(data)
    result = replay(str(damaged))
    assert result.returncode == 0, result.stderr
    assert f"the record at byte {chunks[1].chunk_start_offset} is damaged" in result.stderr
    partial, whole = read_recording(damaged), read_recording(recording)
    assert partial.finished and 0 < len(partial.frames) < len(whole.frames)
    assert set(partial.frames) < set(whole.frames)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.mcap"], "cannot read missing.mcap: No such file or directory"),
        (["{not_mcap}"], "is not an MCAP file"),
        (["{recording}", "--from", "2", "--to", "1"], "--from 2 is after --to 1"),
        (["{recording}", "--udp", "udpin:127.0.0.1:0"], "--udp needs udpout:HOST:PORT"),
        (["{recording}", "--udp", "udpout:nowhere"], "bad link address"),
        (["{recording}", "--speed", "3"], "--speed only applies to --udp or --live"),
        (
            ["{recording}", "--udp", "udpout:127.0.0.1:9", "--live"],
            "give --udp or --live, not both",
        ),
        (["{recording}", "--live", "nohost"], "expected HOST:PORT, got 'nohost'"),
        (["{recording}", "--live", "127.0.0.1:-1"], "expected a port from 0 to 65535"),
        (["{recording}", "--animate", "x.png"], "--animate writes .gif or .mp4"),
        (["{recording}", "--speed", "0", "--udp", "udpout:127.0.0.1:9"], "the speed must be > 0"),
        (["{recording}", "--from", "-1"], "expected seconds >= 0"),
    ],
)
def test_bad_input_is_one_line_and_status_2(
    replay, recording: Path, tmp_path: Path, args, message
) -> None:
    not_mcap = tmp_path / "notes.txt"
    not_mcap.write_text("hello, not a recording\n")
    args = [a.format(recording=recording, not_mcap=not_mcap) for a in args]
    result = replay(*args)
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and message in result.stderr


def test_live_serves_every_channel_of_the_recording_at_its_pace(spawn, recording: Path) -> None:
    speed = 4.0
    replay = spawn("replay", recording, "--live", "127.0.0.1:0", "--speed", speed)
    with FoxgloveClient(served_at(replay)) as client:
        client.follow = lambda topic: True
        replay.stdout.wait(lambda line: line.startswith("waiting for a Foxglove client"))
        client.wait_for(["/scene", "/mavlink/4/FORMATION_STATE"])
        client.subscribe(client.channels)
        messages, arrived = [], []
        while (message := client.receive(timeout=60)) is not None:
            messages.append(message)
            arrived.append(time.monotonic())
    assert replay.wait() == 0, "\n".join(replay.stderr.lines)
    assert any(re.fullmatch(r"\d+\.\d s: phase 2 \(form\) started", s) for s in replay.stdout.lines)
    with open(recording, "rb") as file:
        topics = {c.topic for c in make_reader(file).get_summary().channels.values()}
    assert {m.topic for m in messages} == topics
    json_topics = topics - {RAW_TOPIC}
    assert {t: c for t, c in served(messages).items() if t in json_topics} == recorded(
        recording, json_topics
    )
    raw = [f for m in messages if m.topic == RAW_TOPIC for f in parse_entries(m.data, {})]
    assert raw == read_recording(recording).frames
    span = read_recording(recording).duration_s
    assert arrived[-1] - arrived[0] >= 0.8 * span / speed


def test_live_on_a_port_in_use_is_one_line_and_status_2(replay, recording: Path) -> None:
    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        result = replay(str(recording), "--live", f"127.0.0.1:{port}")
    assert result.returncode == 2
    assert result.stderr == (
        f"formation replay: error: cannot serve Foxglove on 127.0.0.1:{port}: "
        "address already in use\n"
    )
