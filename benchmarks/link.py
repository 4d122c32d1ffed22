"""Link load and memory: N vehicle processes at 10 Hz telemetry flying with the GCS in real time.

For each N the launcher starts the GCS (in this process) and N vehicles, which fly two center-mode
conversions (circle, then grid) at the paper's density. From the first phase's start to the last
phase's end the station's observer counts the frames it receives and sends, the frames missing
from each vehicle's MAVLink sequence numbers (lost between vehicle and GCS), and this process's
CPU time; the kernel's UDP receive-buffer drops (all UDP on the machine) are read from
/proc/net/snmp. At the end of every phase the observer also reads the resident memory of the
vehicles (this process's children) from /proc/PID/status; the table shows the last reading: the
mean and largest VmRSS of a vehicle, the largest VmHWM (a vehicle's peak) and the vehicles' total
VmRSS. The project's packages are byte-compiled first (compileall), so that the vehicles start
from cached byte code as an installed package does: compiling the generated dialect costs tens of
MB at its peak.

Goal: under 60 MB resident per vehicle process (its peak, VmHWM).
Run: python benchmarks/link.py [--vehicles 10 25 50] [--quick]
"""

from __future__ import annotations

import argparse
import compileall
import contextlib
import os
import time
from pathlib import Path

from quick import parse_args

import gcs
import protocol
import vehicle_sim
from gcs.launcher import LaunchConfig, launch
from gcs.modes import Mode
from gcs.scenario import Scenario, Step
from gcs.station import StationConfig
from gcs.station.observer import EventKind, NullObserver
from gcs.tables import format_table
from vehicle_sim import paper

GOAL_MB = 60.0
HEADERS = [
    "vehicles",
    "window s",
    "rx frames/s",
    "tx frames/s",
    "lost (seq gaps)",
    "dropped by link",
    "kernel UDP drops",
    "GCS CPU",
    "reached",
    "RSS mean MB",
    "RSS max MB",
    "peak (HWM) MB",
    "RSS total MB",
]
FULL = {"vehicles": [10, 25, 50], "slot_rate": 5.0}
QUICK = {"vehicles": [3], "slot_rate": 20.0}


def udp_receive_drops() -> int | None:
    """The kernel's count of UDP datagrams dropped for a full receive buffer (Linux)."""
    snmp = Path("/proc/net/snmp")
    if not snmp.exists():
        return None
    names, values = (line.split() for line in snmp.read_text().splitlines() if line[:4] == "Udp:")
    return int(dict(zip(names, values, strict=True))["RcvbufErrors"])


def child_pids() -> list[int]:
    """The processes whose parent is this one, from /proc (Linux): the launcher's vehicles."""
    me, pids = os.getpid(), []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):  # a process that ended meanwhile
            if int(stat.read_text().rpartition(")")[2].split()[1]) == me:
                pids.append(int(stat.parent.name))
    return pids


def resident_mb(pid: int) -> tuple[float, float]:
    """A process's resident memory now and at its peak (VmRSS, VmHWM), in MB."""
    lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    kb = dict(line.split()[:2] for line in lines if line.startswith(("VmRSS:", "VmHWM:")))
    return int(kb["VmRSS:"]) / 1024, int(kb["VmHWM:"]) / 1024


def compile_packages() -> None:
    """Byte-compile protocol, vehicle_sim and gcs where the vehicles will import them from."""
    for package in (protocol, vehicle_sim, gcs):
        compileall.compile_dir(Path(package.__file__).parent, quiet=1)


class Meter(NullObserver):
    """Counts frames and sequence gaps, and CPU time, between the first phase start and the
    last phase end; reads the vehicles' memory at every phase end."""

    def __init__(self) -> None:
        self.measuring = False
        self.rx = self.tx = self.dropped = self.missing = 0
        self._seq: dict[tuple[int, int], int] = {}
        self.started = self.cpu = self.wall = 0.0
        self.memory: list[tuple[float, float]] = []

    def frame(self, direction, time_s, peer, raw, msg) -> None:
        if direction == "tx":
            self.tx += self.measuring
            return
        if msg is None:
            self.dropped += self.measuring
            return
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        last = self._seq.get(source)
        if last is not None and self.measuring:
            self.missing += (msg.get_seq() - last - 1) % 256
        self._seq[source] = msg.get_seq()
        self.rx += self.measuring

    def event(self, time_s: float, kind: str, data: dict) -> None:
        if kind == EventKind.PHASE_STARTED and not self.measuring:
            self.measuring = True
            self.started, self._cpu0 = time.perf_counter(), time.process_time()
        elif kind == EventKind.PHASE_FINISHED:
            self.wall = time.perf_counter() - self.started
            self.cpu = time.process_time() - self._cpu0
            self.memory = [resident_mb(pid) for pid in child_pids()]


def memory_columns(memory: list[tuple[float, float]]) -> list:
    """Mean and largest VmRSS, largest VmHWM and total VmRSS of the vehicles (MB)."""
    if not memory:
        return ["n/a"] * 4
    rss, peak = zip(*memory, strict=True)
    mean = sum(rss) / len(rss)
    return [round(mean, 1), round(max(rss), 1), round(max(peak), 1), round(sum(rss))]


def measure(
    n: int, slot_rate: float, telemetry_rate: float
) -> tuple[list, list[tuple[float, float]]]:
    """The table's row for n vehicles, and the (VmRSS, VmHWM) of each vehicle (MB)."""
    steps = (Step("circle", Mode.CENTER), Step("grid", Mode.CENTER))
    scenario = Scenario("link", n, paper.area_for(n), steps)
    config = LaunchConfig(
        StationConfig(n, slot_rate=slot_rate, wait_s=300.0), telemetry_rate=telemetry_rate
    )
    meter = Meter()
    drops_before = udp_receive_drops()
    results = launch(scenario, config, meter)
    drops_after = udp_receive_drops()
    kernel = "n/a" if drops_before is None else drops_after - drops_before
    row = [
        n,
        round(meter.wall, 1),
        round(meter.rx / meter.wall),
        round(meter.tx / meter.wall),
        meter.missing,
        meter.dropped,
        kernel,
        f"{100 * meter.cpu / meter.wall:.0f}%",
        all(r.report.reached for r in results),
        *memory_columns(meter.memory),
    ]
    return row, meter.memory


def arguments() -> argparse.Namespace:
    """The command line (benchmarks/quick.py: --quick)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--vehicles", type=int, nargs="+", help=f"default {' '.join(map(str, FULL['vehicles']))}"
    )
    parser.add_argument("--slot-rate", type=float, help=f"default {FULL['slot_rate']:g}")
    parser.add_argument("--telemetry-rate", type=float, default=10.0)
    return parse_args(parser, FULL, QUICK)


def goal(memory: list[tuple[float, float]]) -> str:
    """The memory goal's line: met if no vehicle's peak (VmHWM) reached GOAL_MB."""
    line = f"goal: under {GOAL_MB:g} MB resident per vehicle process"
    if not memory:
        return f"{line}: n/a (no /proc)"
    peak = max(hwm for _, hwm in memory)
    return f"{line} (largest peak {peak:.1f} MB): {'met' if peak < GOAL_MB else 'missed'}"


def main() -> None:
    args = arguments()
    compile_packages()
    measured = [measure(n, args.slot_rate, args.telemetry_rate) for n in args.vehicles]
    print(format_table(HEADERS, [row for row, _ in measured]))
    print(goal([mb for _, memory in measured for mb in memory]))


if __name__ == "__main__":
    main()
