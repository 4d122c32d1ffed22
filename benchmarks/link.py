"""Link load, memory and CPU: N vehicles at 10 Hz telemetry flying with the GCS in real time, one
process per vehicle (the baseline) and spread over a few processes as the launcher spreads them.

For each N the launcher starts the GCS (in this process) and N vehicles, which fly two center-mode
conversions (circle, then grid) at the paper's density: first with one vehicle per process
(`--per-process 1`), then with the launcher's default spread (`gcs.launcher.spread`: a process
per core, at most 50 vehicles each). From the first phase's start to the last phase's end the
station's observer counts the frames it receives and sends, the frames missing from each
vehicle's MAVLink sequence numbers (lost between vehicle and GCS), this process's CPU time and
the vehicle processes' (utime + stime from /proc/PID/stat); the kernel's UDP receive-buffer drops
(all UDP on the machine) are read from /proc/net/snmp. At the end of every phase the observer
also reads the resident memory of the vehicle processes (this process's children) from
/proc/PID/status; the table shows the last reading: the mean and largest VmRSS of a vehicle
process, the largest VmHWM (a process's peak), the total VmRSS, and that total per vehicle. The
project's packages are byte-compiled first (compileall), so that the vehicles start from cached
byte code as an installed package does: compiling the generated dialect costs tens of MB at its
peak.

Last, the largest N as stock autopilots (`formation vehicle --plain`, PX4, a process each),
whose follower rule the GCS hosts (`gcs.station.pilots.hosted`), with the station in this
process: the same conversions, and the GCS's CPU per hosted vehicle against its CPU per own-rule
vehicle (one process each, the same run), hence how many hosted vehicles one GCS core carries at
that slot rate.

Goals: under 60 MB resident per vehicle process (its peak, VmHWM); spread, under 10 MB and
under a third of the baseline's CPU per vehicle.
Run: python benchmarks/link.py [--vehicles 10 25 50] [--quick]
"""

from __future__ import annotations

import argparse
import compileall
import contextlib
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from quick import parse_args

import gcs
import protocol
import vehicle_sim
from gcs.launcher import Children, LaunchConfig, launch, spread
from gcs.output.tables import format_table
from gcs.planning.modes import Mode
from gcs.planning.scenario import Scenario, Step
from gcs.station import Station, StationConfig
from gcs.station.observer import EventKind, NullObserver
from protocol.link import Link, receive_buffer_for
from protocol.mavlink import GCS_COMPID, GCS_SYSID
from vehicle_sim import paper
from vehicle_sim.params import RuleParams
from vehicle_sim.rates import swarm_frame_rate

GOAL_MB = 60.0
GOAL_PER_VEHICLE_MB = 10.0
GOAL_CPU_SHARE = 1 / 3
"""Spread, a vehicle's CPU under this share of what it costs in a process of its own."""
HEADERS = [
    "vehicles",
    "per process",
    "processes",
    "window s",
    "rx frames/s",
    "tx frames/s",
    "lost (seq gaps)",
    "dropped by link",
    "kernel UDP drops",
    "GCS CPU",
    "vehicles CPU",
    "CPU ms/s per vehicle",
    "reached",
    "RSS mean MB",
    "RSS max MB",
    "peak (HWM) MB",
    "RSS total MB",
    "MB per vehicle",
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


def cpu_seconds(pids: list[int]) -> float:
    """The CPU time (user + system) the processes have used so far (Linux)."""
    total = 0
    for pid in pids:
        with contextlib.suppress(OSError):  # a process that ended meanwhile
            fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
            total += int(fields[11]) + int(fields[12])
    return total / os.sysconf("SC_CLK_TCK")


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
    """Counts frames and sequence gaps, and CPU time (this process's and the vehicles'), between
    the first phase start and the last phase end; reads the vehicles' memory at every phase
    end."""

    def __init__(self) -> None:
        self.measuring = False
        self.rx = self.tx = self.dropped = self.missing = 0
        self._seq: dict[tuple[int, int, int], int] = {}
        self.started = self.cpu = self.vehicles_cpu = self.wall = 0.0
        self.memory: list[tuple[float, float]] = []

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        if direction == "tx":
            self.tx += self.measuring
            return
        if msg is None:
            self.dropped += self.measuring
            return
        source = (network, msg.get_srcSystem(), msg.get_srcComponent())
        last = self._seq.get(source)
        if last is not None and self.measuring:
            self.missing += (msg.get_seq() - last - 1) % 256
        self._seq[source] = msg.get_seq()
        self.rx += self.measuring

    def event(self, time_s: float, kind: str, data: dict) -> None:
        if kind == EventKind.PHASE_STARTED and not self.measuring:
            self.measuring = True
            self.started, self._cpu0 = time.perf_counter(), time.process_time()
            self._vehicles_cpu0 = cpu_seconds(child_pids())
        elif kind == EventKind.PHASE_FINISHED:
            self.wall = time.perf_counter() - self.started
            self.cpu = time.process_time() - self._cpu0
            pids = child_pids()
            self.vehicles_cpu = cpu_seconds(pids) - self._vehicles_cpu0
            self.memory = [resident_mb(pid) for pid in pids]


def memory_columns(memory: list[tuple[float, float]], n: int) -> list:
    """Mean and largest VmRSS, largest VmHWM and total VmRSS of the vehicle processes, and that
    total per vehicle (MB)."""
    if not memory:
        return ["n/a"] * 5
    rss, peak = zip(*memory, strict=True)
    mean = sum(rss) / len(rss)
    sizes = [mean, max(rss), max(peak)]
    return [*(round(mb, 1) for mb in sizes), round(sum(rss)), round(sum(rss) / n, 1)]


@dataclass(frozen=True)
class Measured:
    """One run's row, each vehicle process's (VmRSS, VmHWM) in MB, and the vehicles' CPU time
    per vehicle and second of flight."""

    row: list
    memory: list[tuple[float, float]]
    cpu_per_vehicle: float
    gcs_cpu_per_vehicle: float


def scenario_for(n: int) -> Scenario:
    steps = (Step("circle", Mode.CENTER), Step("grid", Mode.CENTER))
    return Scenario("link", n, paper.area_for(n), steps)


def measure(n: int, per_process: int | None, slot_rate: float, telemetry_rate: float) -> Measured:
    """n vehicles, per_process in each process (None: the launcher's default spread)."""
    config = LaunchConfig(
        StationConfig(n, slot_rate=slot_rate, wait_s=300.0),
        telemetry_rate=telemetry_rate,
        per_process=per_process,
    )
    groups = spread(n, per_process)
    meter = Meter()
    drops_before = udp_receive_drops()
    results = launch(scenario_for(n), config, meter)
    kernel = kernel_drops(drops_before)
    return measured(n, [max(len(g) for g in groups), len(groups)], meter, kernel, results)


def measure_hosted(n: int, slot_rate: float, telemetry_rate: float) -> Measured:
    """n stock PX4 autopilots, a process each, their rule hosted by a station in this process."""
    # A hosted vehicle must cover U_max in a slot (docs/processes.md, "Vehicle kinds").
    max_speed = 2 * RuleParams().u_max * slot_rate
    frames = swarm_frame_rate(n, slot_rate, telemetry_rate)
    meter = Meter()
    with (
        Link(
            "udpin:127.0.0.1:0",
            source_system=GCS_SYSID,
            source_component=GCS_COMPID,
            receive_buffer=receive_buffer_for(frames),
        ) as link,
        Children() as children,
    ):
        for sysid in range(1, n + 1):
            command = [
                sys.executable, "-m", "gcs.cli", "vehicle", "--plain",
                f"--sysid={sysid}",
                f"--vehicles={n}",
                f"--connect=udpout:127.0.0.1:{link.port}",
                f"--telemetry-rate={telemetry_rate!r}",
                f"--max-speed={max_speed!r}",
            ]  # fmt: skip
            children.start([sysid], command)
        config = StationConfig(n, slot_rate=slot_rate, wait_s=300.0)
        drops_before = udp_receive_drops()
        results = Station(link, config, meter, check=children.check).run(scenario_for(n))
    kernel = kernel_drops(drops_before)
    return measured(n, ["1 (hosted)", n], meter, kernel, results)


def kernel_drops(before: int | None) -> int | str:
    return "n/a" if before is None else udp_receive_drops() - before


def measured(n: int, processes: list, meter: Meter, kernel: int | str, results) -> Measured:
    """The row of a run: processes are its "per process" and "processes" columns."""
    cpu_per_vehicle = meter.vehicles_cpu / meter.wall / n
    row = [
        n,
        *processes,
        round(meter.wall, 1),
        round(meter.rx / meter.wall),
        round(meter.tx / meter.wall),
        meter.missing,
        meter.dropped,
        kernel,
        f"{100 * meter.cpu / meter.wall:.0f}%",
        f"{100 * meter.vehicles_cpu / meter.wall:.0f}%",
        round(1000 * cpu_per_vehicle, 1),
        all(r.report.reached for r in results),
        *memory_columns(meter.memory, n),
    ]
    return Measured(row, meter.memory, cpu_per_vehicle, meter.cpu / meter.wall / n)


def arguments() -> argparse.Namespace:
    """The command line (benchmarks/quick.py: --quick)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--vehicles", type=int, nargs="+", help=f"default {' '.join(map(str, FULL['vehicles']))}"
    )
    parser.add_argument("--slot-rate", type=float, help=f"default {FULL['slot_rate']:g}")
    parser.add_argument("--telemetry-rate", type=float, default=10.0)
    return parse_args(parser, FULL, QUICK)


def met(ok: bool) -> str:
    return "met" if ok else "missed"


def goal(memory: list[tuple[float, float]]) -> str:
    """The memory goal's line: met if no vehicle process's peak (VmHWM) reached GOAL_MB."""
    line = f"goal: under {GOAL_MB:g} MB resident per vehicle process"
    if not memory:
        return f"{line}: n/a (no /proc)"
    peak = max(hwm for _, hwm in memory)
    return f"{line} (largest peak {peak:.1f} MB): {met(peak < GOAL_MB)}"


def spread_goals(n: int, alone: Measured, spread_: Measured) -> str:
    """The spread run's goals for n vehicles, against the baseline measured in the same run."""
    share = spread_.cpu_per_vehicle / alone.cpu_per_vehicle
    line = f"goal at {n}, spread: CPU per vehicle {share:.2f} of a process each (under "
    line += f"{GOAL_CPU_SHARE:.2f}): {met(share < GOAL_CPU_SHARE)}"
    if not spread_.memory:
        return f"{line}; memory n/a (no /proc)"
    per_vehicle = sum(rss for rss, _ in spread_.memory) / n
    ok = per_vehicle < GOAL_PER_VEHICLE_MB
    return f"{line}; {per_vehicle:.1f} MB per vehicle (under {GOAL_PER_VEHICLE_MB:g}): {met(ok)}"


def hosted_line(n: int, slot_rate: float, own: Measured, hosted: Measured) -> str:
    """The GCS's CPU per hosted vehicle, against an own-rule one's, and hosted vehicles a core."""
    per_core = 1 / hosted.gcs_cpu_per_vehicle
    return (
        f"hosted at {n}: GCS CPU {1000 * hosted.gcs_cpu_per_vehicle:.1f} ms/s per hosted vehicle "
        f"against {1000 * own.gcs_cpu_per_vehicle:.1f} per own-rule vehicle (a process each): "
        f"{per_core:.0f} hosted vehicles per GCS core at {slot_rate:g} slots/s"
    )


def main() -> None:
    args = arguments()
    compile_packages()
    runs = []
    for n in args.vehicles:
        for per_process in (1, None):
            runs.append(measure(n, per_process, args.slot_rate, args.telemetry_rate))
            print(f"measured {n} vehicles, per process: {per_process or 'spread'}", flush=True)
    largest = args.vehicles[-1]
    hosted = measure_hosted(largest, args.slot_rate, args.telemetry_rate)
    print(f"measured {largest} hosted vehicles", flush=True)
    print(format_table(HEADERS, [run.row for run in runs] + [hosted.row]))
    print(goal([mb for run in runs[::2] for mb in run.memory]))
    for n, alone, spread_ in zip(args.vehicles, runs[::2], runs[1::2], strict=True):
        print(spread_goals(n, alone, spread_))
    print(hosted_line(largest, args.slot_rate, runs[-2], hosted))


if __name__ == "__main__":
    main()
