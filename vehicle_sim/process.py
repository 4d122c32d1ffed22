"""The vehicle process: a `vehicle_sim.vehicle.Vehicle` (or a plain autopilot's
`vehicle_sim.autopilot.PlainVehicle`) on a UDP link, with its clocks.

HEARTBEAT, EXTENDED_SYS_STATE, GPS_RAW_INT and HOME_POSITION every second, LOCAL_POSITION_NED
and GLOBAL_POSITION_INT at the telemetry rate, its step every step period (the follower rule's
decision every 1/slot_rate seconds in real time, none in lockstep, which decides on
FORMATION_TICK; a plain autopilot's flight toward its setpoint), and its timeouts on every turn of
the loop. Answers go back to the address the request came from. On SIGTERM or SIGINT it prints
one JSON line, its exact final state (float64 position) and its link counters, and exits with
status 0.
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import time
from collections.abc import Callable, Iterator
from typing import TextIO

from protocol.impair import Impairment
from protocol.link import EVERYONE, Link
from protocol.mavlink import HEARTBEAT_PERIOD_S, VEHICLE_COMPID
from protocol.timers import Timer
from vehicle_sim.autopilot import PlainConfig, PlainVehicle
from vehicle_sim.common import CommonConfig, CommonVehicle
from vehicle_sim.vehicle import Vehicle

MAX_WAIT_S = 0.5
"""The loop looks at `running` at least this often."""


class Stopped(BaseException):
    """SIGTERM arrived. A BaseException, as KeyboardInterrupt is: raised wherever the signal
    lands, it must not be taken for an error by the code it interrupts (the parser's guard
    against untrusted bytes catches every Exception)."""


def _stop(signum: int, frame: object) -> None:
    raise Stopped


@contextlib.contextmanager
def until_stopped() -> Iterator[None]:
    """SIGTERM or SIGINT ends the block quietly; the previous handlers are back after it."""
    previous = {s: signal.signal(s, _stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    except (Stopped, KeyboardInterrupt):
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def open_link(
    config: CommonConfig,
    connect: str,
    signing_key: bytes | None = None,
    impairment: Impairment | None = None,
) -> Link:
    """The vehicle's link to its GCS; LinkError if it cannot be opened."""
    return Link(
        connect,
        source_system=config.sysid,
        source_component=VEHICLE_COMPID,
        signing_key=signing_key,
        link_id=config.network,  # a signed stream is (link id, system, component): one a network
        impairment=impairment,
        network=config.network,
    )


def vehicle_of(config: CommonConfig, now: float) -> CommonVehicle:
    """The vehicle a configuration describes: a PlainVehicle for a PlainConfig, else a Vehicle."""
    return (PlainVehicle if isinstance(config, PlainConfig) else Vehicle)(config, now)


def serve(
    vehicle: CommonVehicle,
    link: Link,
    running: Callable[[], bool] = lambda: True,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Fly the vehicle on the link while running() holds: announce it, keep its clocks, and
    answer every frame. A thread can serve a vehicle as well as a process."""
    now = clock()
    beat, telemetry = Timer(now + HEARTBEAT_PERIOD_S), Timer(now)
    step = Timer(now + (vehicle.step_period or 0.0))
    for msg in vehicle.announce(now):
        link.send(msg, to=EVERYONE)
    while running():
        now = clock()
        due = vehicle.beat_messages(now) if beat.due(now, HEARTBEAT_PERIOD_S) else []
        if telemetry.due(now, vehicle.telemetry_period):
            due += vehicle.telemetry_messages(now)
        if step.due(now, vehicle.step_period):
            due += vehicle.step(now)
        link.send_batch(due, to=EVERYONE)
        deadlines = [beat.next]
        for timer, period in ((telemetry, vehicle.telemetry_period), (step, vehicle.step_period)):
            if period is not None:
                deadlines.append(timer.next)
        wait = min(max(min(deadlines) - clock(), 0.0), MAX_WAIT_S)
        for received in link.poll(wait):
            for reply in vehicle.receive(received.msg, clock()):
                link.send(reply, to=received.peer)
        # After the frames: those that queued up while this process was stalled still count.
        for told in vehicle.watchdog(clock()):
            link.send(told, to=EVERYONE)


def report_line(vehicle: CommonVehicle, link: Link) -> str:
    """The JSON line a vehicle prints when stopped: its exact final state and link counters."""
    return json.dumps(vehicle.report() | {"link": link.stats.summary()})


def run_vehicle(
    config: CommonConfig,
    connect: str,
    signing_key: bytes | None = None,
    out: TextIO = sys.stdout,
    impairment: Impairment | None = None,
) -> int:
    """Run one vehicle (plain for a PlainConfig) until SIGTERM or SIGINT; LinkError if its link
    cannot be opened."""
    link = open_link(config, connect, signing_key, impairment)
    vehicle = vehicle_of(config, time.monotonic())
    try:
        with until_stopped():
            serve(vehicle, link)
    finally:
        print(report_line(vehicle, link), file=out, flush=True)
        link.close()
    return 0
