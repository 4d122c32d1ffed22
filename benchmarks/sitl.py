"""Real autopilots at scale: how many ArduCopter and PX4 SITL instances fly one formation on this
machine in real time, against our own vehicles in the same scenario.

Each row is `formation launch --sitl KIND:N` run in this process (`gcs.launcher.launch`): N SITL
instances of one kind, started at the paper's density around the origin, take off to 10 m, fly
one conversion to a circle (center mode) at the slot rate their speed allows
(`gcs.sitl.sitl_slot_rate`: 1 slot a second with ArduCopters, 2 with PX4s), and land. Beside each
row of SITL instances, the same scenario at the same slot rate with N of our own vehicles (a
process per core). Columns: the phase reached, its slots and collisions, its wall time; the
station's CPU and its children's (the SITL processes, or our vehicle processes) over the phase;
and the lag of the slowest hosted vehicle behind its setpoint: for each SITL vehicle the median
(and 95th percentile) distance between where its GLOBAL_POSITION_INT puts it and the latest
setpoint the station sent it, while the phase flies, and the largest of those over the vehicles.
The time from start to flying (boot, arming, climb) and to landed is in the table too.

Needs FORMATION_ARDUPILOT_SITL and FORMATION_PX4_SITL (or --sitl-dir).
Run: python benchmarks/sitl.py [--runs ardupilot:4 ardupilot:8 ... px4:8] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

from link import Meter
from quick import parse_args

from gcs.launcher import GATHER_TIMEOUT_S, LaunchConfig, launch
from gcs.output.tables import format_table
from gcs.planning.modes import Mode
from gcs.planning.scenario import Scenario, Step
from gcs.sitl import find_binaries, parse_sitl, sitl_slot_rate
from gcs.station import StationConfig
from gcs.station.observer import EventKind
from gcs.station.pilots.handshake import READY_TIMEOUT_S
from protocol.geodetic import DEFAULT_ORIGIN, DEGREES_E7, to_local
from protocol.mavlink import dialect, frame_header
from vehicle_sim import paper
from vehicle_sim.params import RuleParams

FULL = {
    "runs": ["ardupilot:4", "ardupilot:8", "ardupilot:16", "ardupilot:24", "px4:4", "px4:8"],
    "plot": "out/benchmarks/sitl.png",
}
QUICK = {"runs": ["ardupilot:2"], "plot": None}
"""About 100 s even so (the autopilots boot for 42 s): not among tests/test_benchmarks.py's."""
HEADERS = [
    "vehicles",
    "kind",
    "slots/s",
    "to flying s",
    "reached",
    "slots",
    "collisions",
    "phase s",
    "GCS CPU",
    "children CPU",
    "slowest lag m (median)",
    "slowest lag m (p95)",
    "landed s",
]
SETPOINT_ID = dialect.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT


class SitlMeter(Meter):
    """Meter, plus the setpoints sent to each vehicle and its distance to the latest one at each
    GLOBAL_POSITION_INT while the phase flies, and when the phase began and the landing ended."""

    def __init__(self) -> None:
        super().__init__()
        self.lags: dict[int, list[float]] = {}
        self.began = time.perf_counter()
        self.flying_s = self.landed_s = 0.0
        self._setpoint: dict[int, tuple[float, float]] = {}
        self._decoder = dialect.MAVLink(None)

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        super().frame(direction, time_s, peer, raw, msg, network)
        if direction == "tx" and frame_header(raw).msgid == SETPOINT_ID:
            sent = self._decoder.decode(bytearray(raw))
            self._setpoint[sent.target_system] = _local(sent.lat_int, sent.lon_int)
        elif msg is not None and msg.get_type() == "GLOBAL_POSITION_INT" and self.measuring:
            target = self._setpoint.get(msg.get_srcSystem())
            if target is not None and msg.lat:
                here = _local(msg.lat, msg.lon)
                distance = ((here[0] - target[0]) ** 2 + (here[1] - target[1]) ** 2) ** 0.5
                self.lags.setdefault(msg.get_srcSystem(), []).append(distance)

    def event(self, time_s: float, kind: str, data: dict) -> None:
        if kind == EventKind.PHASE_STARTED:
            self.flying_s = time.perf_counter() - self.began
        was_measuring = self.measuring
        super().event(time_s, kind, data)
        if kind == EventKind.PHASE_FINISHED and was_measuring:
            self.measuring = False
            print(
                f"  {data['name']}: reached {data['reached']} in {data['slots']} slots", flush=True
            )
        if kind == EventKind.LANDED:
            self.landed_s = data["after_s"]
        if kind in (EventKind.VEHICLE_WAITING, EventKind.VEHICLE_REFUSED, EventKind.VEHICLE_LOST):
            print(f"  {kind}: {json.dumps(data)}", flush=True)

    def slowest(self, quantile: float) -> float | None:
        """The largest over the vehicles of each one's lag at this quantile."""
        lags = [_quantile(values, quantile) for values in self.lags.values() if values]
        return max(lags) if lags else None


def _local(lat_int: int, lon_int: int) -> tuple[float, float]:
    north, east, _ = to_local(DEFAULT_ORIGIN, lat_int / DEGREES_E7, lon_int / DEGREES_E7)
    return float(north), float(east)


def _quantile(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100)[round(100 * q) - 1] if len(values) > 1 else values[0]


def scenario(n: int) -> Scenario:
    """One conversion to a circle, center mode, at the paper's density for n."""
    return Scenario("circle", n, paper.area_for(n), (Step("circle", Mode.CENTER),))


def measure(kind: str, n: int, sitl_dir: str | None, own: bool) -> list:
    """The row of n SITL instances of a kind, or (own) of n of our vehicles at their slot rate."""
    rate = sitl_slot_rate([kind], RuleParams().u_max, 6.0)
    station = StationConfig(n, slot_rate=rate, wait_s=GATHER_TIMEOUT_S + READY_TIMEOUT_S)
    sitl = () if own else ((kind, n),)
    binaries = {} if own else find_binaries([kind], sitl_dir)
    config = LaunchConfig(station, sitl=sitl, sitl_binaries=binaries)
    meter = SitlMeter()
    print(f"{n} {'own vehicles' if own else kind} at {rate:g} slots/s", flush=True)
    (result,) = launch(scenario(n), config, meter)
    median, p95 = meter.slowest(0.5), meter.slowest(0.95)
    return [
        n,
        "own" if own else kind,
        rate,
        round(meter.flying_s, 1),
        result.report.reached,
        result.report.slots,
        result.report.collisions,
        round(result.wall_s, 1),
        f"{100 * meter.cpu / meter.wall:.0f}%",
        f"{100 * meter.vehicles_cpu / meter.wall:.0f}%",
        "n/a" if median is None else round(median, 2),
        "n/a" if p95 is None else round(p95, 2),
        round(meter.landed_s, 1) if not own else "n/a",
    ]


def plot(rows: list[list], path: str) -> None:
    """Slots to reach the circle and the slowest vehicle's median lag, against N, per kind and
    slot rate."""
    from gcs.output.plots import plt, save

    figure, (slots, lag) = plt.subplots(1, 2, figsize=(11, 4.5))
    for kind, rate in sorted({(row[1], row[2]) for row in rows}):
        mine = [row for row in rows if (row[1], row[2]) == (kind, rate)]
        label = f"{kind} at {rate:g} slots/s"
        slots.plot([r[0] for r in mine], [r[5] for r in mine], "o-", label=label)
        if kind != "own":
            lag.plot([r[0] for r in mine], [r[10] for r in mine], "o-", label=label)
    slots.set_ylabel("slots to reach the circle")
    lag.set_ylabel("slowest vehicle's median lag behind its setpoint (m)")
    for axes in (slots, lag):
        axes.set_xlabel("vehicles")
        axes.legend()
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save(figure, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", metavar="KIND:N")
    parser.add_argument("--sitl-dir", metavar="DIR")
    parser.add_argument("--plot", metavar="PNG")
    args = parse_args(parser, FULL, QUICK)
    rows = []
    for run in args.runs:
        ((kind, n),) = parse_sitl(run)
        rows.append(measure(kind, n, args.sitl_dir, own=False))
        rows.append(measure(kind, n, args.sitl_dir, own=True))
        print(format_table(HEADERS, rows), flush=True)
    print(format_table(HEADERS, rows))
    if args.plot:
        plot(rows, args.plot)
        print(f"plot: {args.plot}", file=sys.stderr)


if __name__ == "__main__":
    main()
