"""Scale: the paper scenario flown in real time by the GCS and N vehicles on one MAVLink network.

For each N the launcher (`gcs.launcher.launch`, as `formation launch --vehicles N`) starts the GCS
in this process and N vehicles spread over a few fleet processes, at the paper's density (area,
start square, far center and arena scaled to N), with the default telemetry for N
(`vehicle_sim.options.telemetry_rate_for`) and the station's receive buffer sized for the swarm
(`protocol.link.receive_buffer_for`). From the first phase's start to the last phase's end the
station's observer (benchmarks/link.py's Meter) counts the frames in and out of the GCS, the
frames missing from each vehicle's MAVLink sequence numbers (frames lost), the GCS's CPU time
and the vehicle processes', and the longest time between two frames the GCS read (it was busy:
planning, relaying, sampling) with the frames that arrive in such a time at the measured rate,
against what the receive buffer holds; the kernel's UDP receive-buffer drops (all UDP on the
machine) come from /proc/net/snmp. Memory is read at every phase's end: the peak (VmHWM) of the
GCS and of each vehicle process, added up (every process's peak, an upper bound of the peak
total). Nothing is recorded (no MCAP writer process).

One network holds at most 250 vehicles (MAVLink system ids); 1000 needs several networks, which
are not built yet.

Goal (issue 11): 250 vehicles with 0 frames lost and under 2 GB in total.
Run: python benchmarks/scale.py [--vehicles 15 100 250] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from link import Meter, child_pids, resident_mb, udp_receive_drops
from quick import parse_args

from gcs.commands.gcs import named_scenario
from gcs.launcher import GATHER_TIMEOUT_S, LaunchConfig, launch, spread
from gcs.station import StationConfig
from gcs.station.observer import EventKind
from gcs.tables import format_table
from protocol.link import DATAGRAM_COST_BYTES, Link, receive_buffer_for
from protocol.mavlink import DEFAULT_SLOT_RATE, GCS_COMPID, GCS_SYSID
from vehicle_sim.options import swarm_frame_rate, telemetry_rate_for

GOAL_VEHICLES = 250
GOAL_TOTAL_MB = 2048.0
HEADERS = [
    "vehicles",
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
FULL = {
    "vehicles": [15, 100, 250],
    "slot_rate": DEFAULT_SLOT_RATE,
    "plot": "out/benchmarks/scale.png",
}
QUICK = {"vehicles": [4], "slot_rate": 20.0, "plot": None}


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

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        super().frame(direction, time_s, peer, raw, msg)
        if direction == "rx" and self.measuring:
            if self._last_rx is not None:
                self.longest_gap = max(self.longest_gap, time_s - self._last_rx)
            self._last_rx = time_s

    def event(self, time_s: float, kind: str, data: dict) -> None:
        super().event(time_s, kind, data)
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
    row: list
    lost: int
    total_mb: float
    rx_rate: float
    tx_rate: float
    cpu_share: tuple[float, float]


def measure(n: int, slot_rate: float) -> Measured:
    """The paper scenario for n vehicles, flown once in real time."""
    scenario = named_scenario("paper", n)
    station = StationConfig(n, slot_rate=slot_rate, wait_s=GATHER_TIMEOUT_S)
    rate = telemetry_rate_for(n)
    config = LaunchConfig(station, telemetry_rate=rate)
    meter = ScaleMeter(n)
    drops_before = udp_receive_drops()
    began = time.perf_counter()
    results = launch(scenario, config, meter)
    wall = time.perf_counter() - began
    drops_after = udp_receive_drops()
    kernel = "n/a" if drops_before is None else drops_after - drops_before
    gcs_peak = meter.peaks.get(os.getpid(), 0.0)
    total = sum(meter.peaks.values())
    granted = granted_buffer(receive_buffer_for(swarm_frame_rate(n, slot_rate, rate)))
    gcs_cpu, vehicles_cpu = meter.cpu / meter.wall, meter.vehicles_cpu / meter.wall
    row = [
        n,
        len(spread(n)),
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
    return Measured(n, row, meter.missing + meter.dropped, total, rx, tx, (gcs_cpu, vehicles_cpu))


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
    """Frames per second in and out of the GCS, CPU shares and peak memory against N."""
    from gcs.plots import plt, save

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
        axes.set_xlabel("vehicles (paper's density, one network)")
        axes.legend()
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save(figure, path)


def goal(runs: list[Measured]) -> str:
    line = f"goal: {GOAL_VEHICLES} vehicles with 0 frames lost and under {GOAL_TOTAL_MB:g} MB"
    at = [run for run in runs if run.n == GOAL_VEHICLES]
    if not at:
        return f"{line}: not measured"
    (run,) = at
    met = run.lost == 0 and run.total_mb < GOAL_TOTAL_MB
    verdict = "met" if met else "missed"
    return f"{line} ({run.lost} lost, {run.total_mb:.0f} MB): {verdict}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", help="default 15 100 250")
    parser.add_argument("--slot-rate", type=float, help=f"default {DEFAULT_SLOT_RATE:g}")
    parser.add_argument("--plot", metavar="PNG", help=f"default {FULL['plot']}")
    args = parse_args(parser, FULL, QUICK)
    compile_apart()
    runs = []
    for n in args.vehicles:
        print(f"flying the paper scenario with {n} vehicles", flush=True)
        runs.append(measure(n, args.slot_rate))
    print(format_table(HEADERS, [run.row for run in runs]))
    print(goal(runs))
    print(f"net.core.rmem_max = {rmem_max()} bytes")
    print("1000 vehicles need several MAVLink networks (system ids 1..250): not built yet")
    if args.plot:
        plot(runs, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
