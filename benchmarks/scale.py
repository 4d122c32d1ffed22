"""Scale: the paper scenario flown in real time by the GCS and N vehicles, on the defaults.

For each N the launcher (`gcs.launcher.launch`, as `formation launch --vehicles N` with no other
option) starts the GCS in this process and N vehicles spread over a few fleet processes, at the
paper's density (area, start square, far center and arena scaled to N), with the slot rate and
the telemetry the defaults choose for N (`vehicle_sim.rates.slot_rate_for`,
`telemetry_rate_for`) and the station's receive buffer sized for the swarm
(`protocol.link.receive_buffer_for`). "N+hog" flies N with a CPU hog beside it (a busy process
for the whole run). The station lowers its slot rate when it falls behind real time and raises
it again when it has room (`gcs.station.pace`): the table says the rate chosen, how often it
changed and the slowest it went to, with the failsafe holds of the vehicles and the vehicles
lost (goals: 0 and 0) and the phases reached (goal: all).

From the first phase's start to the last phase's end the station's observer (benchmarks/link.py's
Meter) counts the frames in and out of the GCS, the frames missing from each vehicle's MAVLink
sequence numbers (frames lost), the GCS's CPU time and the vehicle processes', and the longest
time between two frames the GCS read (it was busy: planning, relaying, sampling) with the frames
that arrive in such a time at the measured rate, against what the receive buffer holds; the
kernel's UDP receive-buffer drops (all UDP on the machine) come from /proc/net/snmp. Memory is
read at every phase's end: the peak (VmHWM) of the GCS and of each vehicle process, added up
(every process's peak, an upper bound of the peak total). Nothing is recorded (no MCAP writer
process).

One network holds at most 250 vehicles (MAVLink system ids): beyond, the launcher shares them
evenly over as many networks as they need (1000: four of 250), a UDP port of the station each.
A size may take its own slot rate: `--vehicles 250 1000:2` flies 1000 at 2 slots a second.

Goals (issue 11): 250 vehicles with 0 frames lost and under 2 GB in total; 1000 vehicles with
every phase reached, under 1% of frames lost and under 6 GB. Goals (issue 20): on the defaults,
at every size and beside a hog, no failsafe hold, no vehicle lost, every phase reached.
Run: python benchmarks/scale.py [--vehicles 15 250 1000 1000+hog] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from link import Meter, child_pids, resident_mb, udp_receive_drops
from quick import parse_args

from gcs.commands.gcs import named_scenario
from gcs.launcher import GATHER_TIMEOUT_S, LaunchConfig, launch
from gcs.output.tables import format_table
from gcs.station import StationConfig
from gcs.station.observer import EventKind
from protocol.link import DATAGRAM_COST_BYTES, Link, receive_buffer_for
from protocol.mavlink import GCS_COMPID, GCS_SYSID
from vehicle_sim.rates import slot_rate_for, swarm_frame_rate, telemetry_rate_for

GOAL_VEHICLES = 250
GOAL_TOTAL_MB = 2048.0
LARGE_VEHICLES = 1000
LARGE_TOTAL_MB = 6144.0
LARGE_LOST = 0.01
HEADERS = [
    "vehicles",
    "hog",
    "slots/s",
    "rate changes",
    "slowest slots/s",
    "failsafe holds",
    "vehicles lost",
    "networks",
    "processes",
    "telemetry Hz",
    "receive buffer MB",
    "buffer holds (frames)",
    "longest rx gap ms",
    "frames in that gap",
    "wall s",
    "flight s",
    "phases reached",
    "collisions",
    "rx frames/s",
    "tx frames/s",
    "lost (seq gaps)",
    "dropped by link",
    "kernel UDP drops",
    "GCS CPU",
    "vehicles CPU",
    "GCS peak MB",
    "peak total MB",
    "MB per vehicle",
]
FULL = {"vehicles": ["15", "250", "1000", "1000+hog"], "plot": "out/benchmarks/scale.png"}
QUICK = {"vehicles": ["4:20"], "plot": None}
HOG = [sys.executable, "-c", "while True: pass"]


class ScaleMeter(Meter):
    """Meter, plus a progress line at every phase's end, the peaks (VmHWM) of the GCS and of
    every vehicle process seen, and the longest time between two frames read: the GCS busy
    elsewhere (planning, say) while frames queue in its receive buffer."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = n
        self.peaks: dict[int, float] = {}
        self.longest_gap = 0.0
        self._last_rx: float | None = None
        self.rates: list[float] = []
        self.holds = self.lost = 0

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        super().frame(direction, time_s, peer, raw, msg, network)
        if direction == "rx" and self.measuring:
            if self._last_rx is not None:
                self.longest_gap = max(self.longest_gap, time_s - self._last_rx)
            self._last_rx = time_s

    def event(self, time_s: float, kind: str, data: dict) -> None:
        super().event(time_s, kind, data)
        if kind == EventKind.SLOT_RATE:
            self.rates.append(data["rate"])
            print(f"  {self.n} vehicles: {data['text']}", flush=True)
        self.holds += kind == EventKind.VEHICLE_STATUS and "holding" in data["text"]
        self.lost += kind == EventKind.VEHICLE_LOST
        if kind == EventKind.PHASE_FINISHED:
            for pid in [os.getpid(), *child_pids()]:
                self.peaks[pid] = max(self.peaks.get(pid, 0.0), resident_mb(pid)[1])
            reached = "reached" if data["reached"] else "not reached"
            rate = self.rx / max(self.wall, 1e-9)
            print(
                f"  {self.n} vehicles: {data['name']} {reached} in {data['slots']} slots, "
                f"{data['collisions']} collisions, {rate:.0f} frames/s in so far",
                flush=True,
            )


@dataclass(frozen=True)
class Measured:
    n: int
    hog: bool
    row: list
    lost: int
    lost_share: float
    reached: bool
    total_mb: float
    rx_rate: float
    tx_rate: float
    cpu_share: tuple[float, float]
    holds: int
    vehicles_lost: int


@contextlib.contextmanager
def cpu_hog(on: bool) -> Iterator[None]:
    """A busy process beside the block (if on), started through a shell that leaves it: not a
    child of this process, so not counted among the vehicles."""
    if not on:
        yield
        return
    command = f"{shlex.join(HOG)} >/dev/null 2>&1 & echo $!"
    pid = int(subprocess.run(["sh", "-c", command], capture_output=True, check=True).stdout)
    try:
        yield
    finally:
        os.kill(pid, signal.SIGKILL)


def measure(n: int, slot_rate: float, hog: bool = False) -> Measured:
    """The paper scenario for n vehicles, flown once in real time (beside a CPU hog)."""
    scenario = named_scenario("paper", n)
    station = StationConfig(n, slot_rate=slot_rate, wait_s=GATHER_TIMEOUT_S)
    rate = telemetry_rate_for(n)
    config = LaunchConfig(station, telemetry_rate=rate)
    largest = max(count for _, count in config.network_shares)
    meter = ScaleMeter(n)
    drops_before = udp_receive_drops()
    began = time.perf_counter()
    with cpu_hog(hog):
        results = launch(scenario, config, meter)
    wall = time.perf_counter() - began
    drops_after = udp_receive_drops()
    kernel = "n/a" if drops_before is None else drops_after - drops_before
    gcs_peak = meter.peaks.get(os.getpid(), 0.0)
    total = sum(meter.peaks.values())
    granted = granted_buffer(receive_buffer_for(swarm_frame_rate(largest, slot_rate, rate)))
    gcs_cpu, vehicles_cpu = meter.cpu / meter.wall, meter.vehicles_cpu / meter.wall
    row = [
        n,
        "yes" if hog else "no",
        slot_rate,
        len(meter.rates),
        min([slot_rate, *meter.rates]),
        meter.holds,
        meter.lost,
        config.network_count,
        len(config.groups()),
        round(rate, 2),
        round(granted / 2**20, 1),
        granted // DATAGRAM_COST_BYTES,
        round(1000 * meter.longest_gap),
        round(meter.longest_gap * meter.rx / meter.wall),
        round(wall, 1),
        round(meter.wall, 1),
        f"{sum(r.report.reached for r in results)}/{len(results)}",
        sum(r.report.collisions for r in results),
        round(meter.rx / meter.wall),
        round(meter.tx / meter.wall),
        meter.missing,
        meter.dropped,
        kernel,
        f"{100 * gcs_cpu:.0f}%",
        f"{100 * vehicles_cpu:.0f}%",
        round(gcs_peak),
        round(total),
        round(total / n, 1),
    ]
    rx, tx = meter.rx / meter.wall, meter.tx / meter.wall
    lost = meter.missing + meter.dropped
    share = lost / max(meter.rx + meter.missing, 1)
    reached = all(r.report.reached for r in results)
    cpu = (gcs_cpu, vehicles_cpu)
    return Measured(n, hog, row, lost, share, reached, total, rx, tx, cpu, meter.holds, meter.lost)


def compile_apart() -> None:
    """benchmarks/link.py's compile_packages in a child, so that its peak memory is not counted
    as the GCS's."""
    code = "from link import compile_packages; compile_packages()"
    subprocess.run([sys.executable, "-c", code], cwd=Path(__file__).parent, check=True)


def granted_buffer(asked: int) -> int:
    """The receive buffer the kernel grants a station's link that asks for this much."""
    with Link(
        "udpin:127.0.0.1:0",
        source_system=GCS_SYSID,
        source_component=GCS_COMPID,
        receive_buffer=asked,
    ) as link:
        return link.receive_buffer_bytes


def rmem_max() -> str:
    """net.core.rmem_max: the largest SO_RCVBUF Linux grants (it then reserves twice that)."""
    path = Path("/proc/sys/net/core/rmem_max")
    return path.read_text().strip() if path.exists() else "n/a"


def plot(runs: list[Measured], path: str) -> None:
    """Frames per second in and out of the GCS, CPU shares and peak memory against N (the runs
    without a hog)."""
    from gcs.output.plots import plt, save

    runs = [run for run in runs if not run.hog]
    n = [run.n for run in runs]
    figure, (frames, cpu, memory) = plt.subplots(1, 3, figsize=(15, 4.5))
    frames.plot(n, [r.rx_rate for r in runs], "o-", label="into the GCS")
    frames.plot(n, [r.tx_rate for r in runs], "s-", label="out of the GCS (orders, relays)")
    frames.set_ylabel("frames / s")
    cpu.plot(n, [100 * r.cpu_share[0] for r in runs], "o-", label="GCS")
    cpu.plot(n, [100 * r.cpu_share[1] for r in runs], "s-", label="vehicle processes")
    cpu.axhline(200, color="black", ls=":", label="2 cores")
    cpu.set_ylabel("CPU (% of one core)")
    memory.plot(n, [r.total_mb for r in runs], "o-", label="peak total")
    memory.axhline(GOAL_TOTAL_MB, color="tab:red", ls=":", label="goal at 250: 2 GB")
    memory.set_ylabel("MB")
    for axes in (frames, cpu, memory):
        axes.set_xlabel("vehicles (paper's density; 250 a network)")
        axes.legend()
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save(figure, path)


def goals(runs: list[Measured]) -> list[str]:
    """The issue's two goals, each met, missed or not measured."""
    line = f"goal: {GOAL_VEHICLES} vehicles with 0 frames lost and under {GOAL_TOTAL_MB:g} MB"
    large = (
        f"goal: {LARGE_VEHICLES} vehicles with every phase reached, under {100 * LARGE_LOST:g}% "
        f"of frames lost and under {LARGE_TOTAL_MB:g} MB"
    )
    out = []
    for text, n, met in (
        (line, GOAL_VEHICLES, lambda r: r.lost == 0 and r.total_mb < GOAL_TOTAL_MB),
        (
            large,
            LARGE_VEHICLES,
            lambda r: r.reached and r.lost_share < LARGE_LOST and r.total_mb < LARGE_TOTAL_MB,
        ),
    ):
        at = [run for run in runs if run.n == n]
        if not at:
            out.append(f"{text}: not measured")
            continue
        run = at[0]
        verdict = "met" if met(run) else "missed"
        figures = f"{run.lost} lost ({100 * run.lost_share:.2f}%), {run.total_mb:.0f} MB"
        out.append(f"{text} ({figures}, all reached: {run.reached}): {verdict}")
    return out


def envelope(runs: list[Measured]) -> list[str]:
    """Issue 20's goal for each run: no failsafe hold, no vehicle lost, every phase reached."""
    out = []
    for run in runs:
        beside = " beside a CPU hog" if run.hog else ""
        met = run.holds == 0 and run.vehicles_lost == 0 and run.reached
        out.append(
            f"goal: {run.n} vehicles{beside} on the defaults with no failsafe hold, no vehicle "
            f"lost and every phase reached ({run.holds} holds, {run.vehicles_lost} lost, all "
            f"reached: {run.reached}): {'met' if met else 'missed'}"
        )
    return out


def size(text: str) -> tuple[int, float | None, bool]:
    """A --vehicles entry: N, N:SLOTS_PER_S, either with +hog (a CPU hog beside the run)."""
    hog = text.endswith("+hog")
    n, _, rate = text.removesuffix("+hog").partition(":")
    return int(n), float(rate) if rate else None, hog


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--vehicles",
        nargs="+",
        metavar="N[:SLOTS_PER_S][+hog]",
        help="default 15 250 1000 1000+hog (slot rate: the default for N)",
    )
    parser.add_argument("--plot", metavar="PNG", help=f"default {FULL['plot']}")
    args = parse_args(parser, FULL, QUICK)
    compile_apart()
    runs = []
    for n, given, hog in map(size, args.vehicles):
        rate = given or slot_rate_for(n)
        beside = ", a CPU hog beside" if hog else ""
        print(
            f"flying the paper scenario with {n} vehicles at {rate:g} slots/s{beside}", flush=True
        )
        runs.append(measure(n, rate, hog))
    print(format_table(HEADERS, [run.row for run in runs]))
    print("\n".join(goals(runs) + envelope(runs)))
    print(f"net.core.rmem_max = {rmem_max()} bytes")
    if args.plot:
        plot(runs, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
