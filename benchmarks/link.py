"""Link load: N vehicle processes at 10 Hz telemetry flying with the ground station in real time.

For each N the launcher starts the GCS (in this process) and N vehicles, which fly two center-mode
conversions (circle, then grid) at the paper's density. From the first phase's start to the last
phase's end the station's observer counts the frames it receives and sends, the frames missing
from each vehicle's MAVLink sequence numbers (lost between vehicle and GCS), and this process's
CPU time; the kernel's UDP receive-buffer drops (all UDP on the machine) are read from
/proc/net/snmp. Run: python benchmarks/link.py [--vehicles 10 25 50]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from gcs.launcher import LaunchConfig, launch
from gcs.scenario import Scenario, Step
from gcs.station import StationConfig
from gcs.station.observer import NullObserver
from gcs.tables import format_table

PAPER_AREA_PER_VEHICLE = 28800.0 / 15


def udp_receive_drops() -> int | None:
    """The kernel's count of UDP datagrams dropped for a full receive buffer (Linux)."""
    snmp = Path("/proc/net/snmp")
    if not snmp.exists():
        return None
    names, values = (line.split() for line in snmp.read_text().splitlines() if line[:4] == "Udp:")
    return int(dict(zip(names, values, strict=True))["RcvbufErrors"])


class Meter(NullObserver):
    """Counts frames and sequence gaps, and CPU time, between the first phase start and the
    last phase end."""

    def __init__(self) -> None:
        self.measuring = False
        self.rx = self.tx = self.dropped = self.missing = 0
        self._seq: dict[tuple[int, int], int] = {}
        self.started = self.cpu = self.wall = 0.0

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
        if kind == "phase_started" and not self.measuring:
            self.measuring = True
            self.started, self._cpu0 = time.perf_counter(), time.process_time()
        elif kind == "phase_finished":
            self.wall = time.perf_counter() - self.started
            self.cpu = time.process_time() - self._cpu0


def measure(n: int, slot_rate: float, telemetry_rate: float) -> list:
    steps = (Step("circle", "center"), Step("grid", "center"))
    scenario = Scenario("link", n, PAPER_AREA_PER_VEHICLE * n, steps)
    config = LaunchConfig(
        StationConfig(n, slot_rate=slot_rate, wait_s=300.0), telemetry_rate=telemetry_rate
    )
    meter = Meter()
    drops_before = udp_receive_drops()
    results = launch(scenario, config, meter)
    drops_after = udp_receive_drops()
    kernel = "n/a" if drops_before is None else drops_after - drops_before
    return [
        n,
        round(meter.wall, 1),
        round(meter.rx / meter.wall),
        round(meter.tx / meter.wall),
        meter.missing,
        meter.dropped,
        kernel,
        f"{100 * meter.cpu / meter.wall:.0f}%",
        all(r.report.reached for r in results),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, nargs="+", default=[10, 25, 50])
    parser.add_argument("--slot-rate", type=float, default=5.0)
    parser.add_argument("--telemetry-rate", type=float, default=10.0)
    args = parser.parse_args()
    rows = [measure(n, args.slot_rate, args.telemetry_rate) for n in args.vehicles]
    headers = [
        "vehicles",
        "window s",
        "rx frames/s",
        "tx frames/s",
        "lost (seq gaps)",
        "dropped by link",
        "kernel UDP drops",
        "GCS CPU",
        "reached",
    ]
    print(format_table(headers, rows))


if __name__ == "__main__":
    main()
