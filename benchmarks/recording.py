"""Recording and live view cost, and replay reading speed.

1. A GCS Link's receive loop (udpin on 127.0.0.1, one FORMATION_STATE per datagram from a
   hundred vehicles' addresses) with each of these as its on_frame, in cycles of one round
   each, within one run: nothing; a Recorder; Observers(recorder) (as the station has it,
   without the live view); Observers(recorder, live) with a LiveView watched by a Foxglove client
   subscribed to the shipped layout's topics (docs/foxglove-layout.json); the same with a client
   subscribed to every topic (each frame decoded and sent). Frames/s of the loop (only the time
   in poll counts, not the sending); a cost is paired, from the rates of one cycle (median over
   the cycles). The clients are processes of their own (`python -m gcs.live.client`). Then how
   long close() waits for the writer process to finish the file.
2. The writer process alone: frames/s it turns into MCAP (raw + decoded JSON), fed by a Recorder.
3. Reading a recording back (read_recording, and the mcap package's reader for comparison).

Goals: recording costs under 20% of the loop's frame rate, the live view under 10% of the
recording loop's; reading >= 100k frames/s.
Run: python benchmarks/recording.py [--rounds N] [--batch B] [--frames N] [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.reader import make_reader
from quick import parse_args

from gcs.live.server import LiveView
from gcs.output.tables import format_table
from gcs.recording.channels import SCHEMAS
from gcs.recording.reader import read_recording
from gcs.recording.recorder import Recorder
from gcs.recording.wire import RAW_TOPIC, RawFrame, parse_entries
from gcs.station.observer import Observers
from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, dialect

VEHICLES = 100
LAYOUT_TOPICS = ("/scene", "/log", "/events")
"""What Foxglove subscribes to with docs/foxglove-layout.json: its panels' topics."""
SUBSCRIBE_TIMEOUT_S = 30.0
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


def drain(hub: Link, batch: int) -> tuple[int, float, float]:
    """Poll until batch frames came, or a second without any (UDP may drop a datagram);
    returns the frames and the time spent in the polls that got some: wall-clock, and this
    thread's CPU (which other processes on the cores do not disturb)."""
    got, wall, cpu = 0, 0.0, 0.0
    while got < batch:
        start, start_cpu = time.perf_counter(), time.thread_time()
        received = len(hub.poll(1.0))
        if not received:
            break
        wall += time.perf_counter() - start
        cpu += time.thread_time() - start_cpu
        got += received
    return got, wall, cpu


@dataclass
class Rates:
    """The loop's frames, wall-clock and CPU seconds in each round, by hook."""

    frames: dict[str, list[int]]
    wall: dict[str, list[float]]
    cpu: dict[str, list[float]]

    def rate(self, name: str) -> float:
        """Frames/s (wall-clock) over every round of one hook."""
        return sum(self.frames[name]) / sum(self.wall[name])

    def cpu_us(self, name: str) -> float:
        """The loop thread's CPU per frame (us) over every round of one hook."""
        return 1e6 * sum(self.cpu[name]) / sum(self.frames[name])

    def cost(self, name: str, base: str, clock: str = "wall") -> float:
        """1 - the median, over the cycles, of the hook's rate over base's in the same cycle:
        paired, so that the load of other work on the machine, which drifts, cancels."""
        seconds = getattr(self, clock)
        ratios = [
            (f / s) / (fb / sb)
            for f, s, fb, sb in zip(
                self.frames[name], seconds[name], self.frames[base], seconds[base], strict=True
            )
        ]
        return 1 - statistics.median(ratios)


def receive_rates(rounds: int, batch: int, hooks: dict[str, Callable | None]) -> Rates:
    """The loop with each hook as its on_frame: rounds cycles of one round per hook, in an
    order shuffled each cycle (seeded), so that no hook always follows the same one."""
    hub = Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID)
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(VEHICLES)]
    for s in senders:
        s.bind(("127.0.0.1", 0))
    frames = state_frames(batch)
    names = list(hooks)
    rates = Rates(*({name: [] for name in names} for _ in range(3)))
    try:
        for cycle in range(rounds):
            for name in random.Random(cycle).sample(names, len(names)):
                hub.on_frame = hooks[name]
                for i, frame in enumerate(frames):
                    senders[i % VEHICLES].sendto(frame, ("127.0.0.1", hub.port))
                got, wall, cpu = drain(hub, batch)
                rates.frames[name].append(got)
                rates.wall[name].append(wall)
                rates.cpu[name].append(cpu)
    finally:
        hub.close()
        for s in senders:
            s.close()
    return rates


@contextlib.contextmanager
def watched(topics: tuple[str, ...] = ()) -> Iterator[tuple[LiveView, list[Counter]]]:
    """A LiveView with every vehicle's channel made, watched by a client process subscribed to
    these topics (all if none); yields the view and, after the block, the client's counts."""
    live = LiveView(
        "127.0.0.1", 0, (RawFrame(0, 0, ("127.0.0.1", 0), f) for f in state_frames(VEHICLES))
    )
    client = subprocess.Popen(
        [sys.executable, "-m", "gcs.live.client", live.url, *topics],
        stdout=subprocess.PIPE,
        text=True,
    )
    counts: list[Counter] = []
    try:
        wanted = len(topics) or len(SCHEMAS) + 1 + VEHICLES  # JSON channels, raw, decoded
        if not live.wait_for_subscriptions(wanted, SUBSCRIBE_TIMEOUT_S):
            raise SystemExit(f"the Foxglove client did not subscribe to {wanted} channels")
        yield live, counts
    finally:
        live.close()
        client.send_signal(signal.SIGTERM)
        out, _ = client.communicate(timeout=SUBSCRIBE_TIMEOUT_S)
        counts.append(Counter(json.loads(out.splitlines()[-1])))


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
        with watched(LAYOUT_TOPICS) as (layout, _), watched() as (every, every_counts):
            recorder = Recorder(folder / "loop.mcap", command_line=["benchmark"])
            time.sleep(1.0)  # the writer process starts
            hooks = {
                "none": None,
                "recorder": recorder.frame,
                "observers": Observers(recorder).frame,  # the station's, without the live view
                "layout": Observers(recorder, layout).frame,
                "every": Observers(recorder, every).frame,
            }
            rates = receive_rates(args.rounds, args.batch, hooks)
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
    without, with_recorder, observed = (rates.rate(n) for n in ("none", "recorder", "observers"))
    cost = rates.cost("recorder", "none")
    live = ("layout", "every")
    live_cost = {name: rates.cost(name, "observers") for name in live}
    live_cpu = {name: rates.cost(name, "observers", "cpu") for name in live}
    recorded = sum(sum(rates.frames[name]) for name in hooks if hooks[name] is not None)
    decoded = sum(n for topic, n in every_counts[0].items() if topic not in (*SCHEMAS, RAW_TOPIC))
    rows = [
        ["receive loop, no recorder", "frames/s", round(without)],
        ["receive loop, recorder", "frames/s", round(with_recorder)],
        ["recording cost", "% of frame rate", round(100 * cost, 1)],
        ["receive loop, Observers(recorder)", "frames/s", round(observed)],
        ["receive loop, + live view, layout's topics", "frames/s", round(rates.rate("layout"))],
        ["receive loop, + live view, every topic", "frames/s", round(rates.rate("every"))],
        ["live cost, layout's topics", "% of frame rate", round(100 * live_cost["layout"], 1)],
        ["live cost, every topic", "% of frame rate", round(100 * live_cost["every"], 1)],
        ["loop's CPU, Observers(recorder)", "us/frame", round(rates.cpu_us("observers"), 2)],
        ["loop's CPU, + live view, layout's topics", "us/frame", round(rates.cpu_us("layout"), 2)],
        ["loop's CPU, + live view, every topic", "us/frame", round(rates.cpu_us("every"), 2)],
        ["live cost, layout's topics", "% of loop's CPU", round(100 * live_cpu["layout"], 1)],
        ["live cost, every topic", "% of loop's CPU", round(100 * live_cpu["every"], 1)],
        ["every topic: the client got", "decoded messages", decoded],
        [f"close() after {recorded} frames", "s (writer catching up)", round(drain_s, 3)],
        ["writer process", "frames/s", round(writer)],
        ["file size", "bytes/frame", round(size / count, 1)],
        ["read_recording", "frames/s", round(count / ours_s)],
        ["mcap reader, raw channel", "frames/s", round(count / mcap_s)],
    ]
    print(format_table(["measure", "unit", "value"], rows))
    met = {True: "met", False: "missed"}
    print(
        f"goals: recording cost < 20%: {met[cost < 0.2]}; live view (layout's topics) < 10%: "
        f"{met[live_cost['layout'] < 0.1]} (frame rate), {met[live_cpu['layout'] < 0.1]} (CPU); "
        "reading >= 100k frames/s: "
        f"{met[count / ours_s >= 100_000]}"
    )


if __name__ == "__main__":
    main()
