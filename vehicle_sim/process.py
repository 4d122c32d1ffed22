"""The vehicle process: a `process_core.Vehicle` on a UDP link, with its clocks.

HEARTBEAT every second, LOCAL_POSITION_NED at the telemetry rate, and in real time one decision
of the follower rule every 1/slot_rate seconds (in lockstep only on FORMATION_TICK). Answers go
back to the address the request came from. On SIGTERM or SIGINT it prints one JSON line, its
exact final state (float64 position) and its link counters, and exits with status 0.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from typing import TextIO

from protocol.link import Link
from protocol.mavlink import HEARTBEAT_PERIOD_S, VEHICLE_COMPID
from vehicle_sim.process_core import Vehicle, VehicleConfig

MAX_WAIT_S = 0.5


class Stopped(Exception):
    """SIGTERM arrived."""


def _stop(signum: int, frame: object) -> None:
    raise Stopped


class Timer:
    """A periodic deadline that keeps its rate: when late it skips, it does not burst."""

    def __init__(self, first: float) -> None:
        self.next = first

    def due(self, now: float, period: float | None) -> bool:
        if period is None or now < self.next:
            return False
        self.next += period
        if self.next < now:
            self.next = now + period
        return True


def run_vehicle(
    config: VehicleConfig,
    connect: str,
    signing_key: bytes | None = None,
    out: TextIO = sys.stdout,
) -> int:
    """Run one vehicle until SIGTERM or SIGINT; LinkError if its link cannot be opened."""
    link = Link(
        connect,
        source_system=config.sysid,
        source_component=VEHICLE_COMPID,
        signing_key=signing_key,
    )
    clock = time.monotonic
    vehicle = Vehicle(config, clock())
    previous = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
    now = clock()
    beat, telemetry = Timer(now + HEARTBEAT_PERIOD_S), Timer(now)
    slot = Timer(now + vehicle.slot_period)
    try:
        link.broadcast(vehicle.heartbeat())
        link.broadcast(vehicle.last_state)
        while True:
            now = clock()
            if beat.due(now, HEARTBEAT_PERIOD_S):
                link.broadcast(vehicle.heartbeat())
            if telemetry.due(now, vehicle.telemetry_period):
                link.broadcast(vehicle.telemetry(now))
            if not config.lockstep and slot.due(now, vehicle.slot_period):
                link.broadcast(vehicle.decide(now))
            deadlines = [beat.next, telemetry.next] + ([] if config.lockstep else [slot.next])
            wait = min(max(min(deadlines) - clock(), 0.0), MAX_WAIT_S)
            for received in link.poll(wait):
                for reply in vehicle.receive(received.msg, clock()):
                    link.send(reply, addr=received.peer)
    except (Stopped, KeyboardInterrupt):
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        print(json.dumps(vehicle.report() | {"link": link.stats.summary()}), file=out, flush=True)
        link.close()
    return 0
