"""The operator's commands at scale: how long from a command to every vehicle acting on it.

Each row is `formation launch` of N of our own vehicles (on its defaults: the slot rate its
size asks for) run in this process (`gcs.launcher.launch`), flying the paper's scenario. Once
its first phase has flown for a few seconds, the operator's `hold` goes to every vehicle
through the station's command surface (`Operator.call`, as the control endpoint and Foxglove
call it); once every vehicle has acted, `resume`, then `land`. From the frames the station
receives (its observer) this script takes, for each vehicle, when it first acted: held, its
first FORMATION_STATE flagged PAUSED (a decision that did not move it); landed, its first
HEARTBEAT disarmed (ours fly on the plane: down at once). Columns: the slot period; when the
station's reply came (every COMMAND_ACK in); the median and slowest vehicle to act; the goal,
one slot period plus the link's delay (the median time to a vehicle's COMMAND_ACK, measured in
the same run).

Run: python benchmarks/command_latency.py [--vehicles 15 250 1000] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import threading
import time
from collections import Counter
from pathlib import Path

from quick import parse_args

from gcs.launcher import GATHER_TIMEOUT_S, LaunchConfig, launch
from gcs.output.tables import format_table
from gcs.planning.scenario import paper_scenario
from gcs.station import StationConfig, StationError
from gcs.station.observer import EventKind, NullObserver
from protocol.mavlink import StateFlag, dialect
from vehicle_sim.rates import slot_rate_for

FULL = {"vehicles": [15, 250, 1000], "plot": "out/benchmarks/command_latency.png"}
QUICK = {"vehicles": [4], "plot": None}
HEADERS = [
    "vehicles",
    "slot s",
    "command",
    "reply s",
    "acted s (median)",
    "acted s (slowest)",
    "acted",
    "goal s",
]
FLIES_S = 3.0
"""The phase flies this long before the first command."""
ACT_TIMEOUT_S = 20.0


class Acts(NullObserver):
    """When each vehicle first acted on the command given at `since`, and when it acked it."""

    def __init__(self) -> None:
        self.started = threading.Event()
        self.since = float("inf")
        self.acted: dict[int, float] = {}
        self.acked: dict[int, float] = {}
        self._acting = None

    def watch(self, acting) -> None:
        """From now on, a frame for which acting(msg) holds is its sender acting."""
        self.acted, self.acked, self.since, self._acting = {}, {}, time.time(), acting

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        if direction != "rx" or msg is None or self._acting is None or time_s < self.since:
            return
        sender = msg.get_srcSystem() | network << 8
        if msg.get_type() == "COMMAND_ACK":
            self.acked.setdefault(sender, time_s - self.since)
        elif self._acting(msg):
            self.acted.setdefault(sender, time_s - self.since)

    def event(self, time_s: float, kind: str, data: dict) -> None:
        if kind == EventKind.PHASE_STARTED:
            self.started.set()


def paused(msg) -> bool:
    return msg.get_type() == "FORMATION_STATE" and bool(msg.flags & StateFlag.PAUSED)


def disarmed(msg) -> bool:
    armed = dialect.MAV_MODE_FLAG_SAFETY_ARMED
    return (
        msg.get_type() == "HEARTBEAT"
        and msg.type != dialect.MAV_TYPE_GCS
        and not (msg.base_mode & armed)
    )


def command(call, acts: Acts, n: int, name: str, acting) -> dict:
    """One command to every vehicle: the reply's time, and when each vehicle acted."""
    acts.watch(acting)
    began = time.perf_counter()
    reply = call({"command": name}, "benchmark")
    replied = time.perf_counter() - began
    deadline = time.monotonic() + ACT_TIMEOUT_S
    while len(acts.acted) < n and time.monotonic() < deadline:
        time.sleep(0.05)
    why = reply.get("error") or Counter(a.get("reason") for a in reply["results"].values())
    print(f"  {name}: ok {reply['ok']}, {len(acts.acted)} of {n} acted ({why})", flush=True)
    return {"reply": replied, "acted": dict(acts.acted), "acked": dict(acts.acked)}


def measure(n: int) -> list[list]:
    """The rows of n vehicles: hold, and land."""
    rate = slot_rate_for(n)
    acts = Acts()
    measured: dict[str, dict] = {}

    def commander(call) -> None:
        acts.started.wait()
        time.sleep(FLIES_S)
        measured["hold"] = command(call, acts, n, "hold", paused)
        call({"command": "resume"}, "benchmark")
        measured["land"] = command(call, acts, n, "land", disarmed)

    threads = []

    def serve(call) -> None:
        threads.append(threading.Thread(target=commander, args=(call,), daemon=True))
        threads[0].start()

    station = StationConfig(n, slot_rate=rate, wait_s=GATHER_TIMEOUT_S)
    scenario = paper_scenario(n)
    print(f"{n} vehicles at {rate:g} slots/s", flush=True)
    try:
        launch(scenario, LaunchConfig(station), acts, serve)
    except StationError as exc:
        print(f"  the run ended: {exc}", flush=True)
    for thread in threads:  # the run may end (every vehicle landed) before the count does
        thread.join(timeout=ACT_TIMEOUT_S)
    return [row(n, 1 / rate, name, measured.get(name)) for name in ("hold", "land")]


def row(n: int, slot_s: float, name: str, measured: dict | None) -> list:
    if not measured or not measured["acted"]:
        return [n, round(slot_s, 3), name, "n/a", "n/a", "n/a", "0", "n/a"]
    acted = sorted(measured["acted"].values())
    link = statistics.median(measured["acked"].values()) if measured["acked"] else 0.0
    return [
        n,
        round(slot_s, 3),
        name,
        round(measured["reply"], 3),
        round(statistics.median(acted), 3),
        round(acted[-1], 3),
        f"{len(acted)}/{n}",
        round(slot_s + link, 3),
    ]


def plot(rows: list[list], path: str) -> None:
    """The slowest vehicle's time to act and the goal, against N, per command."""
    from gcs.output.plots import plt, save

    figure, axes = plt.subplots(figsize=(6.5, 4.5))
    for name in ("hold", "land"):
        mine = [r for r in rows if r[2] == name and r[5] != "n/a"]
        axes.plot([r[0] for r in mine], [r[5] for r in mine], "o-", label=f"{name}: slowest")
    goal = [r for r in rows if r[2] == "hold" and r[7] != "n/a"]
    axes.plot([r[0] for r in goal], [r[7] for r in goal], "k--", label="goal (hold)")
    axes.set_xscale("log")
    axes.set_xlabel("vehicles")
    axes.set_ylabel("command to every vehicle acting (s)")
    axes.legend()
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save(figure, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", nargs="+", type=int, metavar="N")
    parser.add_argument("--plot", metavar="PNG")
    args = parse_args(parser, FULL, QUICK)
    rows = []
    for n in args.vehicles:
        rows += measure(n)
        print(format_table(HEADERS, rows), flush=True)
    print(format_table(HEADERS, rows))
    if args.plot:
        plot(rows, args.plot)
        print(f"plot: {args.plot}", file=sys.stderr)


if __name__ == "__main__":
    main()
