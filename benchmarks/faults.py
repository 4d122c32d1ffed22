"""Faults and what they cost: a real `formation gcs` process flies one conversion with N
vehicles while a fault is injected, and the vehicles' true positions are sampled throughout.

The vehicles are `vehicle_sim.vehicle.Vehicle`s served by threads of this process, each on its
own UDP socket (`vehicle_sim.process.serve`), so the benchmark reads where each one really is:
collisions (pairs closer than the collision distance) and the minimum separation come from
those true positions every 40 ms, not from what the GCS was told. A vehicle "killed" falls
silent (its thread stops) and leaves the sky. Rows, each for N = 15 and 50 at the paper's
density: no fault (the baseline: a circle in center mode, and a square in leader mode for the
leader row), 10/20/30% loss with 50-150 ms jitter (`--impair` on the GCS, whose link every
datagram crosses), one and three vehicles killed mid-phase, the leader killed, a vehicle joining
mid-phase, and the GCS killed (then: time until every vehicle holds, until every one has
landed). Detect: from the kill to the GCS's vehicle_lost; re-plan: from vehicle_lost (or
vehicle_admitted) to the new plan. Slots are compared with the same run without the fault. The
last row is the batch simulator with 30% of the exchanged states lost (benchmarks/state_loss.py).

Each real-time row is one run (seed 0), so its slots carry the noise of one run. The whole
benchmark takes about 9 minutes on two cores, the batch row half of it.
Run: python benchmarks/faults.py [--vehicles 15 50] [--batch-trials 1000] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from quick import parse_args
from state_loss import state_loss_rows

from gcs.evaluation.report import SimParams
from gcs.output.plots import plt, save
from gcs.output.tables import format_table
from protocol.link import Link
from vehicle_sim import paper
from vehicle_sim.failsafe import FailsafeTimes
from vehicle_sim.process import open_link, serve
from vehicle_sim.vehicle import Vehicle, VehicleConfig

FULL = {
    "vehicles": [15, 50],
    "slot_rate": 6.0,
    "batch_trials": 1000,
    "fault_after": 3.0,
    "lost_after": 5.0,
    "failsafe": (3.0, 10.0),
    "plot": "out/benchmarks/faults.png",
}
QUICK = {
    "vehicles": [4],
    "slot_rate": 20.0,
    "batch_trials": 2,
    "fault_after": 0.5,
    "lost_after": 1.0,
    "failsafe": (1.0, 1.0),
    "plot": None,
}
QUICK_FAULTS = ("none", "loss 30%", "1 killed", "GCS killed")
SAMPLE_S = 0.04
TELEMETRY_RATE = 2.0
"""LOCAL_POSITION_NED per second per vehicle: the GCS plans from FORMATION_STATE; telemetry is
for displays, kept low so that 50 vehicles in one process leave the cores to the swarm."""
HEADERS = ["fault", "n", "reached", "collisions", "min sep (m)", "detect (s)", "re-plan (s)",
           "all hold (s)", "all landed (s)", "slots", "slots vs none", "wall (s)"]  # fmt: skip


@dataclass(frozen=True)
class Fault:
    """name; formation and mode flown; gcs: extra GCS options; kill: how many vehicles die
    mid-phase (-1: the leader); join: a vehicle joins mid-phase; gcs_dies: the GCS is killed."""

    name: str
    formation: str = "circle"
    mode: str = "center"
    gcs: tuple[str, ...] = ()
    kill: int = 0
    join: bool = False
    gcs_dies: bool = False

    @property
    def baseline(self) -> str:
        return "none, leader" if self.mode == "leader" else "none"


FAULTS = (
    Fault("none"),
    Fault("none, leader", "square", "leader"),
    *(Fault(f"loss {p}%", gcs=(f"--impair=loss={p / 100},jitter={j / 1000},seed=1",))
      for p, j in ((10, 50), (20, 100), (30, 150))),
    Fault("1 killed", kill=1),
    Fault("3 killed", kill=3),
    Fault("leader killed", "square", "leader", kill=-1),
    Fault("1 joining", join=True),
    Fault("GCS killed", gcs_dies=True),
)  # fmt: skip


class GcsProcess:
    """`formation gcs` as a child: its JSON event lines as they come, its results at the end."""

    def __init__(self, args: list[str]) -> None:
        command = [sys.executable, "-m", "gcs.cli", "gcs", "--listen=udpin:127.0.0.1:0",
                   "--events", "--json", "--no-log", *args]  # fmt: skip
        self.process = subprocess.Popen(
            command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        self.events: list[dict] = []
        self.port: int | None = None
        self._changed = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stderr:
            with self._changed:
                if line.startswith("{"):
                    self.events.append(json.loads(line))
                elif "listening on" in line:
                    self.port = int(line.rsplit(":", 1)[1])
                self._changed.notify_all()

    def wait_for(self, found: Callable[[], object], timeout: float = 120.0):
        with self._changed:
            if not self._changed.wait_for(found, timeout):
                raise RuntimeError(f"the GCS did not get there; its events: {self.events[-5:]}")
            return found()

    def event(self, kind: str, after: float = 0.0) -> dict | None:
        return next((e for e in self.events if e["event"] == kind and e["time_s"] >= after), None)

    def results(self) -> list[dict]:
        """The phases flown, once the GCS has exited (stderr stays with the reader thread)."""
        out = self.process.stdout.read()
        if self.process.wait(timeout=600) != 0:
            return []
        return json.loads(out.splitlines()[-1])["phases"]

    def kill(self) -> None:
        self.process.kill()
        self.process.wait()


@dataclass
class Fleet:
    """Vehicles served by threads; each one's thread runs while its sysid is in `flying`."""

    vehicles: dict[int, Vehicle] = field(default_factory=dict)
    flying: set[int] = field(default_factory=set)
    links: list[Link] = field(default_factory=list)
    threads: list[threading.Thread] = field(default_factory=list)

    def start(self, config: VehicleConfig, port: int) -> None:
        vehicle = Vehicle(config, time.monotonic())
        link = open_link(config, f"udpout:127.0.0.1:{port}")
        sysid = config.sysid
        self.vehicles[sysid] = vehicle
        self.flying.add(sysid)
        thread = threading.Thread(target=serve, args=(vehicle, link, lambda: sysid in self.flying))
        thread.start()
        self.links.append(link)
        self.threads.append(thread)

    def positions(self) -> np.ndarray:
        return np.array([self.vehicles[s].position for s in sorted(self.flying)])

    def stop(self) -> None:
        self.flying.clear()
        for thread in self.threads:
            thread.join(timeout=5)
        for link in self.links:
            link.close()


class Separation:
    """The smallest distance between flying vehicles and the pairs that came too close, from
    their true positions sampled every SAMPLE_S on a thread."""

    def __init__(self, fleet: Fleet, collision: float) -> None:
        self.fleet, self.collision = fleet, collision
        self.smallest, self.collided = math.inf, set()
        self._running = True
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()

    def _sample(self) -> None:
        while self._running:
            sysids = sorted(self.fleet.flying)
            if len(sysids) > 1:
                points = self.fleet.positions()
                gaps = np.linalg.norm(points[:, None] - points[None, :], axis=2)
                gaps[np.diag_indices(len(points))] = np.inf
                self.smallest = min(self.smallest, float(gaps.min()))
                for i, j in zip(*np.nonzero(gaps < self.collision), strict=True):
                    if i < j:
                        self.collided.add((sysids[i], sysids[j]))
            time.sleep(SAMPLE_S)

    def stop(self) -> None:
        self._running = False
        self._thread.join()


def configs(n: int, seed: int, args: argparse.Namespace) -> list[VehicleConfig]:
    start = paper.random_start(n, seed, paper.start_side_for(n))
    times = FailsafeTimes(*args.failsafe)
    return [
        VehicleConfig(
            k + 1,
            tuple(start[k]),
            seed=seed,
            slot_rate=args.slot_rate,
            telemetry_rate=TELEMETRY_RATE,
            failsafe=times,
        )  # fmt: skip
        for k in range(n)
    ]


def gcs_arguments(fault: Fault, n: int, args: argparse.Namespace) -> list[str]:
    options = [
        f"--vehicles={n}",
        f"--formation={fault.formation}",
        f"--mode={fault.mode}",
        f"--area={paper.area_for(n)!r}",
        f"--slot-rate={args.slot_rate!r}",
        f"--lost-after={args.lost_after!r}",
        *fault.gcs,
    ]
    if fault.join:
        options.append("--wait=2")
    return options


def fly(fault: Fault, n: int, seed: int, args: argparse.Namespace) -> dict:
    """One run with the fault: the row's figures."""
    began = time.time()
    gcs = GcsProcess(gcs_arguments(fault, n, args))
    port = gcs.wait_for(lambda: gcs.port)
    everyone = configs(n, seed, args)
    fleet = Fleet()
    for config in everyone[:-1] if fault.join else everyone:
        fleet.start(config, port)
    separation = Separation(fleet, SimParams().collision_distance)
    row = {"fault": fault.name, "n": n}
    try:
        started = gcs.wait_for(lambda: gcs.event("phase_started"))
        time.sleep(args.fault_after)
        struck = time.time()
        row |= strike(fault, gcs, fleet, everyone, port, struck)
        phases = [] if fault.gcs_dies else gcs.results()
    finally:
        gcs.kill()
        separation.stop()
        fleet.stop()
    row |= {
        "reached": bool(phases) and phases[-1]["reached"],
        "collisions": len(separation.collided),
        "min_separation": separation.smallest,
        "slots": sum(p["slots"] for p in phases) if phases else None,
        "wall_s": time.time() - began,
        "phase_s": time.time() - started["time_s"],
    }
    return row


def strike(fault, gcs: GcsProcess, fleet: Fleet, everyone, port: int, struck: float) -> dict:
    """Inject the fault at `struck`; the times it took the system to respond."""
    if fault.gcs_dies:
        gcs.kill()
        return {
            "all_hold_s": until(lambda: all(v.failsafe.holding for v in fleet.vehicles.values()))
            - struck,
            "all_landed_s": until(lambda: not any(v.armed for v in fleet.vehicles.values()))
            - struck,
        }
    victims = []
    if fault.kill == -1:
        victims = [gcs.event("plan_computed")["leader"]]
    elif fault.kill:
        victims = sorted(fleet.flying)[1 :: max(len(fleet.flying) // fault.kill, 1)][: fault.kill]
    fleet.flying -= set(victims)
    if fault.join:
        fleet.start(everyone[-1], port)
    if not (victims or fault.join):
        return {}
    news = "vehicle_admitted" if fault.join else "vehicle_lost"
    noticed = gcs.wait_for(lambda: gcs.event(news, struck))["time_s"]
    replanned = gcs.wait_for(lambda: gcs.event("plan_computed", noticed))["time_s"]
    return {"detect_s": noticed - struck, "replan_s": replanned - noticed}


def until(done: Callable[[], bool], timeout: float = 120.0) -> float:
    """The time (time.time()) when done() first holds, polled every 20 ms."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError("timed out")
        time.sleep(0.02)
    return time.time()


def table_rows(rows: list[dict]) -> list[list]:
    baseline = {(r["fault"], r["n"]): r["slots"] for r in rows}
    faults = {f.name: f for f in FAULTS}
    out = []
    for r in rows:
        ratio = r.get("slots_ratio")
        if r["fault"] in faults and r.get("slots"):
            ratio = r["slots"] / baseline[faults[r["fault"]].baseline, r["n"]]
        out.append([
            r["fault"], r["n"], r.get("reached", "-"), r["collisions"],
            _fmt(r["min_separation"], 2), _fmt(r.get("detect_s")), _fmt(r.get("replan_s")),
            _fmt(r.get("all_hold_s")), _fmt(r.get("all_landed_s")), r.get("slots") or "-",
            _fmt(ratio, 2), _fmt(r.get("wall_s"), 1),
        ])  # fmt: skip
    return out


def _fmt(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def batch_row(trials: int, seed: int) -> dict:
    """The batch simulator, 30% of the states lost, as one row of the table."""
    _, lossy = state_loss_rows((0.3,), trials, seed, sys.stderr)
    return {
        "fault": f"batch: 30% states lost, {trials} trials",
        "n": paper.VEHICLES,
        "reached": f"{lossy['reached']:.0%}",
        "collisions": lossy["collisions"],
        "min_separation": lossy["min_separation"],
        "slots": round(lossy["mean_slots"]),
        "slots_ratio": lossy["slots_vs_0"],
    }


def plot(rows: list[dict], path: str) -> None:
    """Minimum separation and slots against the run without the fault, per fault and size."""
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5))
    for n in sorted({r["n"] for r in rows}):
        mine = [r for r in rows if r["n"] == n and "batch" not in r["fault"]]
        names = [r["fault"] for r in mine]
        left.plot(names, [r["min_separation"] for r in mine], "o-", label=f"n = {n}")
        table = {(r["fault"], r["n"]): r.get("slots") for r in rows}
        faults = {f.name: f for f in FAULTS}
        ratios = [
            (r["slots"] / table[(faults[r["fault"]].baseline, n)]) if r.get("slots") else np.nan
            for r in mine
        ]
        right.plot(names, ratios, "o-", label=f"n = {n}")
    left.axhline(SimParams().rule.safety, color="grey", ls="--", label="safety distance")
    left.set_ylabel("minimum separation, true positions (m)")
    right.set_ylabel("slots / slots without the fault")
    for axes in (left, right):
        axes.tick_params(axis="x", rotation=60)
        axes.legend()
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save(figure, path)


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", type=int, nargs="+")
    parser.add_argument("--slot-rate", type=float)
    parser.add_argument("--batch-trials", type=int)
    parser.add_argument("--fault-after", type=float, help="seconds into the phase")
    parser.add_argument("--lost-after", type=float, help="the GCS's --lost-after")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--plot", metavar="PNG")
    args = parse_args(parser, FULL, QUICK)
    return args


def main() -> None:
    args = arguments()
    faults = [f for f in FAULTS if not args.quick or f.name in QUICK_FAULTS]
    rows = []
    for n in args.vehicles:
        for fault in faults:
            print(f"faults: n = {n}, {fault.name} ...", file=sys.stderr, flush=True)
            rows.append(fly(fault, n, args.seed, args))
    rows.append(batch_row(args.batch_trials, args.seed))
    print(format_table(HEADERS, table_rows(rows)))
    if args.plot:
        plot(rows, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
