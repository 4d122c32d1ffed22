"""What a swarm's size asks of its rates, by default: how often each vehicle decides (the slot
rate), reports its position, and gets its setpoint, and how long it waits for one; and the frames
a swarm of n sends its station. A swarm larger than the machine slows down rather than falling
apart (docs/processes.md#overload)."""

from __future__ import annotations

from protocol.mavlink import DEFAULT_SLOT_RATE, DEFAULT_TELEMETRY_RATE, HEARTBEAT_PERIOD_S
from vehicle_sim.common import BEAT_IDS, VEHICLE_TELEMETRY_IDS
from vehicle_sim.failsafe import SETPOINT_TIMEOUT_S

SWARM_TELEMETRY_RATE = 500.0
"""LOCAL_POSITION_NED per second from the whole swarm at most, by default: Skybrush's 250 drones
at 2 Hz on one MAVLink network. The station steers by FORMATION_STATE, not by this telemetry, so a
larger swarm reports its positions less often rather than crowding the link."""

SWARM_SLOT_RATE = 1500.0
"""Decisions per second from the whole swarm at most, by default: two cores fly 250 vehicles at
6 slots/s with room to spare, and not 1000 at 2 beside a busy process (docs/processes.md#overload).
"""
SLOT_RATES = (
    *(100.0, 50.0, 40.0, 30.0, 20.0, 15.0, 12.0, 10.0, 8.0, 6.0, 5.0, 4.0, 3.0),
    *(2.5, 2.0, 1.5, 1.0, 0.75, 0.5, 0.25),
)
"""The slot rates a swarm's default is one of (`slot_rate_for`), fastest first; a station that
falls behind real time steps down them, and up again to the rate it was given
(`gcs.station.pace`)."""


SETPOINT_PERIOD_S = 0.4
"""A station re-sends each vehicle its setpoint this often (2.5 Hz, above PX4's 2 Hz), in a
swarm of up to 200..."""
SWARM_SETPOINT_RATE = 500.0
"""...and beyond, as rarely as keeps the whole swarm's setpoints at this many a second (each
answered by an echo): at 1000 vehicles they, not the slots, were the station's load."""


def telemetry_rate_for(n: int) -> float:
    """The default telemetry rate of each of n vehicles: the whole swarm's at most
    SWARM_TELEMETRY_RATE."""
    return min(DEFAULT_TELEMETRY_RATE, SWARM_TELEMETRY_RATE / n)


def slot_rate_for(n: int) -> float:
    """The default slot rate of a swarm of n: the fastest of SLOT_RATES up to DEFAULT_SLOT_RATE
    at which the whole swarm decides at most SWARM_SLOT_RATE times a second."""
    fitting = (r for r in SLOT_RATES if r <= DEFAULT_SLOT_RATE and n * r <= SWARM_SLOT_RATE)
    return next(fitting, SLOT_RATES[-1])


def swarm_frame_rate(n: int, slot_rate: float, telemetry_hz: float | None = None) -> float:
    """The frames per second n vehicles send a GCS: each a FORMATION_STATE a slot, its
    telemetry (default: the rate for n) and its beat."""
    rate = telemetry_rate_for(n) if telemetry_hz is None else telemetry_hz
    beat = len(BEAT_IDS) / HEARTBEAT_PERIOD_S
    return n * (slot_rate + len(VEHICLE_TELEMETRY_IDS) * rate + beat)


def setpoint_period_for(n: int) -> float:
    """How often a station re-sends each vehicle of a swarm of n its setpoint (and its
    FORMATION_FOLLOW, until it is acknowledged)."""
    return max(SETPOINT_PERIOD_S, n / SWARM_SETPOINT_RATE)


def setpoint_timeout_for(n: int) -> float:
    """How long a vehicle of a swarm of n holds on without a setpoint, by default: PX4's 1 s
    while its station streams at 2.5 Hz, 2.5 stream periods of a larger swarm's."""
    return max(SETPOINT_TIMEOUT_S, 2.5 * setpoint_period_for(n))
