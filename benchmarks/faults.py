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
mid-phase, the GCS killed (then: time until every vehicle holds, until every one has landed), a
vehicle's battery dropped below --battery-return mid-phase (then: until it is home, landed), and
a plan that leaves the station's fence (refused before the first phase: detect is from the
vehicles all in the air to the refusal, and every vehicle must land where it took off), and a
breach held: the vehicles' own fence (not the station's, which has none) cuts across a line
flown in leader mode, so the followers whose goals lie beyond it fly to it and hold there
(detect: from the phase's start to the first one held; how many held, and how far outside the
fence any true position ever was, over BREACH_WATCH_S). Detect:
from the kill (or the battery's drop) to the GCS's vehicle_lost (vehicle_refused); re-plan: from
vehicle_lost (or vehicle_admitted, vehicle_refused) to the new plan. Separation counts the
vehicles in the air (armed). Slots are compared with the same run without the fault. The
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
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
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
from vehicle_sim.fence import Fence
from vehicle_sim.process import open_link, serve
from vehicle_sim.vehicle import Vehicle, VehicleConfig
from vehicle_sim.vertical import IN_AIR, LANDING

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
           "all hold (s)", "all landed (s)", "home (s)", "slots", "slots vs none",
           "wall (s)"]  # fmt: skip
BREACH_WATCH_S = 20.0
"""How long the breach row watches the vehicles at their fence before it stops the GCS."""
RETURN_BELOW = 0.249
"""The charge a battery fault leaves: under the GCS's --battery-return (25%)."""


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
    battery: bool = False
    fenced: bool = False
    breach: bool = False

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
    Fault("battery low", battery=True),
    Fault("plan leaves fence", "line", fenced=True),
    Fault("breach held", "line", "leader", breach=True),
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

    def in_the_air(self) -> list[int]:
        """The vehicles whose threads run and that are armed, by system id."""
        return [s for s in sorted(self.flying) if self.vehicles[s].armed]

    def positions(self, sysids: list[int]) -> np.ndarray:
        return np.array([self.vehicles[s].position for s in sysids])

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
            sysids = self.fleet.in_the_air()
            if len(sysids) > 1:
                points = self.fleet.positions(sysids)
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


def configs(
    n: int, seed: int, args: argparse.Namespace, fence: Fence | None = None
) -> list[VehicleConfig]:
    """The vehicles at their seeded starts (their fence the arena, or `fence`)."""
    start = paper.random_start(n, seed, paper.start_side_for(n))
    times = FailsafeTimes(*args.failsafe)
    fenced = {} if fence is None else {"fence": fence}
    return [
        VehicleConfig(
            k + 1,
            tuple(start[k]),
            seed=seed,
            slot_rate=args.slot_rate,
            telemetry_rate=TELEMETRY_RATE,
            failsafe=times,
            **fenced,
        )  # fmt: skip
        for k in range(n)
    ]


def start_box(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The corners of the box around the vehicles' starts, a ring wider: at 15 vehicles and
    more the paper's line is longer than the starts are wide, so its slots leave it."""
    start = paper.random_start(n, seed, paper.start_side_for(n))
    margin = SimParams().rule.ring_width
    return start.min(axis=0) - margin, start.max(axis=0) + margin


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
    if fault.fenced:
        options.append(f"--fence={args.fence_file}")
    return options


def fly(fault: Fault, n: int, seed: int, args: argparse.Namespace) -> dict:
    """One run with the fault: the row's figures."""
    began = time.time()
    gcs = GcsProcess(gcs_arguments(fault, n, args))
    port = gcs.wait_for(lambda: gcs.port)
    box = start_box(n, seed)
    breach = Fence.rectangle(*(tuple(map(float, corner)) for corner in box))
    everyone = configs(n, seed, args, breach if fault.breach else None)
    fleet = Fleet()
    for config in everyone[:-1] if fault.join else everyone:
        fleet.start(config, port)
    separation = Separation(fleet, SimParams().collision_distance)
    row = {"fault": fault.name, "n": n}
    try:
        if fault.fenced:
            return row | refused(gcs, fleet, everyone, separation, began)
        if fault.breach:
            return row | held(gcs, fleet, box, separation, began)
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


def refused(gcs: GcsProcess, fleet: Fleet, everyone, separation: Separation, began: float) -> dict:
    """A plan that leaves the fence: from every vehicle in the air to the refusal (when the GCS
    began to land them: its landed event's time less its after_s), the landing, and whether
    every one landed where it took off (within a ring)."""
    up: dict[int, float] = {}
    """When each vehicle was first seen done with its climb (in the air, or landing since)."""
    while gcs.process.poll() is None:
        for sysid, vehicle in fleet.vehicles.items():
            if vehicle.vertical.flight in (IN_AIR, LANDING):
                up.setdefault(sysid, time.time())
        time.sleep(0.005)
    landed = gcs.wait_for(lambda: gcs.event("landed"))
    refusal = landed["time_s"] - landed["after_s"]
    ready = max(up.values()) if len(up) == len(fleet.vehicles) else math.nan
    ring = SimParams().rule.ring_width
    home = all(math.dist(fleet.vehicles[c.sysid].position, c.start) <= ring for c in everyone)
    down = not any(v.armed for v in fleet.vehicles.values())
    separation.stop()
    return {
        "reached": f"refused (exit {gcs.process.returncode}), landed at home: {down and home}",
        "collisions": len(separation.collided),
        "min_separation": separation.smallest,
        "detect_s": refusal - ready,
        "all_landed_s": landed["after_s"],
        "wall_s": time.time() - began,
    }


def held(gcs: GcsProcess, fleet: Fleet, box, separation: Separation, began: float) -> dict:
    """Vehicles whose goals lie beyond their own fence: from the phase's start to the first one
    held at it, how many were held, how far outside any true position was (BREACH_WATCH_S)."""
    started = gcs.wait_for(lambda: gcs.event("phase_started"))["time_s"]
    first = until(lambda: any(v.at_fence for v in fleet.vehicles.values()))
    low, high = box
    held, outside = set(), 0.0
    watch_until = time.monotonic() + BREACH_WATCH_S
    while time.monotonic() < watch_until:
        for sysid, vehicle in fleet.vehicles.items():
            if vehicle.at_fence:
                held.add(sysid)
            beyond = np.maximum(np.maximum(low - vehicle.position, vehicle.position - high), 0.0)
            outside = max(outside, float(np.hypot(*beyond)))
        time.sleep(SAMPLE_S)
    gcs.kill()
    separation.stop()
    return {
        "reached": f"held at the fence: {len(held)} of {len(fleet.vehicles)}, "
        f"{outside:.2f} m outside at most",
        "collisions": len(separation.collided),
        "min_separation": separation.smallest,
        "detect_s": first - started,
        "wall_s": time.time() - began,
    }


def strike(fault, gcs: GcsProcess, fleet: Fleet, everyone, port: int, struck: float) -> dict:
    """Inject the fault at `struck`; the times it took the system to respond."""
    if fault.battery:
        return battery_low(gcs, fleet, struck)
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


def battery_low(gcs: GcsProcess, fleet: Fleet, struck: float) -> dict:
    """The middle vehicle's battery under the return charge at `struck`: it leaves, the others
    plan again, it flies home and lands."""
    sysid = sorted(fleet.flying)[len(fleet.flying) // 2]
    vehicle = fleet.vehicles[sysid]
    vehicle.battery = replace(vehicle.battery, charge=RETURN_BELOW)
    left = gcs.wait_for(lambda: gcs.event("vehicle_refused", struck))["time_s"]
    replanned = gcs.wait_for(lambda: gcs.event("plan_computed", left))["time_s"]
    home = gcs.wait_for(lambda: gcs.event("vehicle_home", left))["time_s"]
    landed = until(lambda: not vehicle.armed)
    return {
        "detect_s": left - struck,
        "replan_s": replanned - left,
        "home_s": home - struck,
        "all_landed_s": landed - struck,
    }


def until(done: Callable[[], bool], timeout: float = 120.0) -> float:
    """The time (time.time()) when done() first holds, polled every 20 ms."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            raise RuntimeError("timed out")
        time.sleep(0.02)
    return time.time()


def table_rows(rows: list[dict]) -> list[list]:
    baseline = {(r["fault"], r["n"]): r.get("slots") for r in rows}
    faults = {f.name: f for f in FAULTS}
    out = []
    for r in rows:
        ratio = r.get("slots_ratio")
        if r["fault"] in faults and r.get("slots"):
            ratio = r["slots"] / baseline[faults[r["fault"]].baseline, r["n"]]
        out.append([
            r["fault"], r["n"], r.get("reached", "-"), r["collisions"],
            _fmt(r["min_separation"], 2), _fmt(r.get("detect_s")), _fmt(r.get("replan_s")),
            _fmt(r.get("all_hold_s")), _fmt(r.get("all_landed_s")), _fmt(r.get("home_s")),
            r.get("slots") or "-",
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
    parser.add_argument("--faults", nargs="+", metavar="NAME", help="only these rows")
    args = parse_args(parser, FULL, QUICK)
    return args


def main() -> None:
    args = arguments()
    faults = [f for f in FAULTS if not args.quick or f.name in QUICK_FAULTS]
    if args.faults:
        faults = [f for f in faults if f.name in args.faults]
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        args.fence_file = Path(folder) / "fence.json"
        fly_all(faults, rows, args)
    if not args.faults:
        rows.append(batch_row(args.batch_trials, args.seed))
    print(format_table(HEADERS, table_rows(rows)))
    if args.plot:
        plot(rows, args.plot)
        print(f"wrote {args.plot}")


def fly_all(faults: list[Fault], rows: list[dict], args: argparse.Namespace) -> None:
    """Every fault at every size; the fence's rows with a fence that cuts off a slot."""
    for n in args.vehicles:
        for fault in faults:
            print(f"faults: n = {n}, {fault.name} ...", file=sys.stderr, flush=True)
            if fault.fenced:
                write_fence(args.fence_file, n, args.seed)
            rows.append(fly(fault, n, args.seed, args))
            print(f"faults: {json.dumps(rows[-1])}", file=sys.stderr, flush=True)


def write_fence(path: Path, n: int, seed: int) -> None:
    """The station's fence for the fence's row: the box around the starts (`start_box`)."""
    fence = Fence.rectangle(*(tuple(map(float, corner)) for corner in start_box(n, seed)))
    path.write_text(json.dumps(fence.as_local()))


if __name__ == "__main__":
    main()
