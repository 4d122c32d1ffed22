"""A small GCS that records, for the recording and replay tests: a hub Link and simulated
vehicles, each on its own socket on 127.0.0.1, and a Recorder observing the hub.

    python tests/recording_child.py OUT.mcap [--vehicles N] [--slots K] [--period S]

Per slot, every vehicle sends FORMATION_STATE (and HEARTBEAT every 10 slots) and moves a third of
the way to its goal; the hub relays the states, broadcasts FORMATION_TICK and records a scene.
Phases "approach" and "form" alternate every PHASE_SLOTS slots (K > 0: half of K each); each
starts with FORMATION_FOLLOW to every vehicle, and comes with plan and phase events. One garbage
datagram is refused in slot 2. Prints "ready PORT", then "slot K TIME_S" after each slot. K = 0
runs until a signal: SIGINT and SIGTERM finish the recording (exit status 130 and 143).
"""

import argparse
import math
import signal
import socket
import sys
import time

from gcs.recording.recorder import Recorder, finish_on_signals
from protocol.link import EVERYONE, Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, dialect
from protocol.messages import heartbeat

GARBAGE = b"\xfd\x09garbage, not a frame"
PHASE_SLOTS = 20
PHASES = ("approach", "form")


def report(name: str, phase: int, slots: int) -> dict:
    """Figures under the names of gcs.evaluation.report.PhaseReport."""
    return {
        "name": name,
        "phase": phase,
        "estimated_cost": 100.0 * phase,
        "practical_cost": 120.0 * phase,
        "formation_bias": 0.5 / phase,
        "slots": slots,
        "min_separation": 3.0,
        "collisions": 0,
        "reached": True,
    }


class Swarm:
    def __init__(self, n: int, recorder: Recorder) -> None:
        self.recorder = recorder
        self.hub = Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID)
        self.hub.on_frame = recorder.frame
        address = f"udpout:127.0.0.1:{self.hub.port}"
        self.vehicles = {
            s: Link(address, source_system=s, source_component=VEHICLE_COMPID)
            for s in range(1, n + 1)
        }
        self.positions = {s: (5.0 * s, -20.0) for s in self.vehicles}
        circle = [(2 * math.pi * i / n) for i in range(n)]
        self.slots = [(10 * math.cos(a), 10 * math.sin(a)) for a in circle]
        self.targets = {
            "approach": {s: (2.0 * s, 20.0) for s in self.vehicles},
            "form": dict(zip(self.vehicles, self.slots, strict=True)),
        }
        self.goals: dict[int, tuple[float, float]] = {}
        self.references = {s: 1 for s in self.vehicles if s != 1}
        self.found: set[int] = set()
        self.garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def start_phase(self, now: float, phase: int, slot: int) -> None:
        name = PHASES[(phase - 1) % 2]
        if phase > 1:
            previous = PHASES[(phase - 2) % 2]
            self.recorder.event(now, "phase_finished", report(previous, phase - 1, slot))
        self.goals = self.targets[name]
        plan = {"mode": "center", "leader": None, "center": [0.0, 0.0], "estimated_cost": 1.0}
        self.recorder.event(now, "plan", plan)
        self.recorder.event(now, "phase_started", {"name": name, "phase": phase})
        for s, (x, y) in self.goals.items():
            self.hub.send(dialect.MAVLink_formation_follow_message(s, 1, phase, 0, x, y), to=s)

    def slot(self, k: int, phase: int) -> float:
        for s, v in self.vehicles.items():
            if k % 10 == 0:
                v.send(heartbeat(dialect.MAV_TYPE_QUADROTOR))
            x, y = self.positions[s]
            v.send(dialect.MAVLink_formation_state_message(k, phase, x, y, x, y, 1))
        if k == 2:
            self.garbage.sendto(GARBAGE, ("127.0.0.1", self.hub.port))
        self.relay_states()
        now = time.time()
        if k == 2:
            self.recorder.event(now, "refused", {"reason": "malformed", "count": 1})
        if k % PHASE_SLOTS == 0:
            self.start_phase(now, phase, k)
        self.hub.send(dialect.MAVLink_formation_tick_message(k, phase), to=EVERYONE)
        for s, v in self.vehicles.items():
            v.poll(0.0)
            (x, y), (gx, gy) = self.positions[s], self.goals[s]
            self.positions[s] = (x + (gx - x) / 3, y + (gy - y) / 3)
        self.recorder.scene(now, dict(self.positions), self.goals, self.slots, self.references, {})
        return now

    def relay_states(self) -> None:
        """Poll the hub until every vehicle's state came (2 s at most), relaying each."""
        heard: set[int] = set()
        deadline = time.monotonic() + 2.0
        while heard != self.vehicles.keys() and time.monotonic() < deadline:
            for r in self.hub.poll(0.05):
                if r.msg.get_type() != "FORMATION_STATE":
                    continue
                source = r.msg.get_srcSystem()
                self.hub.forward(r.msg)
                heard.add(source)
                if source not in self.found:
                    self.found.add(source)
                    self.recorder.event(r.time_s, "vehicle_found", {"system": source})


def run(args: argparse.Namespace, recorder: Recorder) -> None:
    swarm = Swarm(args.vehicles, recorder)
    print(f"ready {swarm.hub.port}", flush=True)
    k = 0
    while not args.slots or k < args.slots:
        phase = k // PHASE_SLOTS + 1
        now = swarm.slot(k, phase)
        print(f"slot {k} {now:.6f}", flush=True)
        k += 1
        time.sleep(args.period)
    recorder.event(time.time(), "phase_finished", report(PHASES[(phase - 1) % 2], phase, k))


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--vehicles", type=int, default=4)
    parser.add_argument("--slots", type=int, default=0)
    parser.add_argument("--period", type=float, default=0.02)
    args = parser.parse_args()
    # As a GCS started from a terminal: tests run in the background of a script inherit an
    # ignored SIGINT, which finish_on_signals leaves ignored.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    recorder = Recorder(args.out, parameters=vars(args), seed=7, link="udpin:127.0.0.1:0")
    finish_on_signals(recorder)
    try:
        run(args, recorder)
    except KeyboardInterrupt:
        return 130
    finally:
        recorder.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
