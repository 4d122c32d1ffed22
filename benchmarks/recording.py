"""Recording cost and replay reading speed.

1. A GCS Link's receive loop (udpin on 127.0.0.1, one FORMATION_STATE per datagram from a
   hundred vehicles' addresses), without and with a Recorder as its on_frame, in alternating
   rounds of the same run: frames/s of the loop (only the time in poll counts, not the sending).
   Then how long close() waits for the writer process to finish the file.
2. The writer process alone: frames/s it turns into MCAP (raw + decoded JSON), fed by a Recorder.
3. Reading a recording back (read_recording, and the mcap package's reader for comparison).

Goals: recording costs under 20% of the loop's frame rate; reading >= 100k frames/s.
Run: python benchmarks/recording.py [--rounds N] [--batch B] [--frames N] [--quick]
"""

from __future__ import annotations

import argparse
import socket
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader
from quick import parse_args

from gcs.recording.reader import read_recording
from gcs.recording.recorder import Recorder
from gcs.recording.wire import parse_entries
from gcs.tables import format_table
from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect

VEHICLES = 100
FULL = {"rounds": 60, "batch": 500, "frames": 100_000}
QUICK = {"rounds": 2, "batch": 100, "frames": 2000}


def state_frames(count: int) -> list[bytes]:
    """FORMATION_STATE frames of VEHICLES vehicles, round robin."""
    mavs = [dialect.MAVLink(None, srcSystem=s, srcComponent=1) for s in range(1, VEHICLES + 1)]
    frames = []
    for i in range(count):
        slot, mav = divmod(i, VEHICLES)
        msg = dialect.MAVLink_formation_state_message(slot, 1, 1.5 * i, -2.5, 1.5 * i, -2.0, 3)
        frames.append(msg.pack(mavs[mav]))
    return frames


def drain(hub: Link, batch: int) -> tuple[int, float]:
    """Poll until batch frames came, or a second without any (UDP may drop a datagram);
    returns the frames and the time spent in the polls that got some."""
    got, spent = 0, 0.0
    while got < batch:
        start = time.perf_counter()
        received = len(hub.poll(1.0))
        if not received:
            break
        spent += time.perf_counter() - start
        got += received
    return got, spent


def receive_rate(rounds: int, batch: int, recorder: Recorder) -> tuple[float, float, int]:
    """(frames/s without, frames/s with the recorder, frames recorded): alternating rounds."""
    hub = Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID)
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(VEHICLES)]
    for s in senders:
        s.bind(("127.0.0.1", 0))
    frames = state_frames(batch)
    spent = {False: 0.0, True: 0.0}
    counted = {False: 0, True: 0}
    try:
        for k in range(2 * rounds):
            recording = k % 2 == 1
            hub.on_frame = recorder.frame if recording else None
            for i, frame in enumerate(frames):
                senders[i % VEHICLES].sendto(frame, ("127.0.0.1", hub.port))
            got, seconds = drain(hub, batch)
            counted[recording] += got
            spent[recording] += seconds
    finally:
        hub.close()
        for s in senders:
            s.close()
    return counted[False] / spent[False], counted[True] / spent[True], counted[True]


def writer_rate(path: Path, frames: list[bytes]) -> float:
    """Frames/s from the first frame handed to a Recorder until its file is finished."""
    peers = [("127.0.0.1", 20000 + i) for i in range(VEHICLES)]
    msg = dialect.MAVLink(None).decode(bytearray(frames[0]))  # only whether it is None counts
    with Recorder(path, command_line=["benchmark"]) as recorder:
        time.sleep(1.0)  # let the writer process start, so its start-up is not counted
        start = time.perf_counter()
        now = time.time()
        for i, frame in enumerate(frames):
            recorder.frame("rx", now + i * 1e-5, peers[i % VEHICLES], frame, msg)
    return len(frames) / (time.perf_counter() - start)


def best_of(repeats: int, function) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def raw_by_mcap(path: Path) -> int:
    """The raw frames, read with the mcap package's reader."""
    peers: dict = {}
    with open(path, "rb") as file:
        messages = make_reader(file).iter_messages(topics=["/mavlink/raw"])
        return sum(len(parse_entries(message.data, peers)) for _, _, message in messages)


def arguments() -> argparse.Namespace:
    """The command line (benchmarks/quick.py: --quick)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--rounds", type=int, help=f"rounds of each kind (default {FULL['rounds']})"
    )
    parser.add_argument("--batch", type=int, help=f"datagrams per round (default {FULL['batch']})")
    parser.add_argument(
        "--frames", type=int, help=f"frames for 2. and 3. (default {FULL['frames']})"
    )
    return parse_args(parser, FULL, QUICK)


def main() -> None:
    args = arguments()
    with tempfile.TemporaryDirectory() as directory:
        folder = Path(directory)
        recorder = Recorder(folder / "loop.mcap", command_line=["benchmark"])
        time.sleep(1.0)  # the writer process starts
        without, with_recorder, recorded = receive_rate(args.rounds, args.batch, recorder)
        start = time.perf_counter()
        recorder.close()
        drain_s = time.perf_counter() - start
        path = folder / "frames.mcap"
        frames = state_frames(args.frames)
        writer = writer_rate(path, frames)
        size = path.stat().st_size
        ours_s = best_of(3, lambda: read_recording(path))
        count = len(read_recording(path).frames)
        mcap_s = best_of(1, lambda: raw_by_mcap(path))
    cost = 1 - with_recorder / without
    rows = [
        ["receive loop, no recorder", "frames/s", round(without)],
        ["receive loop, recorder", "frames/s", round(with_recorder)],
        ["recording cost", "% of frame rate", round(100 * cost, 1)],
        [f"close() after {recorded} frames", "s (writer catching up)", round(drain_s, 3)],
        ["writer process", "frames/s", round(writer)],
        ["file size", "bytes/frame", round(size / count, 1)],
        ["read_recording", "frames/s", round(count / ours_s)],
        ["mcap reader, raw channel", "frames/s", round(count / mcap_s)],
    ]
    print(format_table(["measure", "unit", "value"], rows))
    met = {True: "met", False: "missed"}
    print(
        f"goals: recording cost < 20%: {met[cost < 0.2]}; reading >= 100k frames/s: "
        f"{met[count / ours_s >= 100_000]}"
    )


if __name__ == "__main__":
    main()
