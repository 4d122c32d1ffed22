"""How a station flies: its swarm's size, rule, clock, patience and losses (`StationConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field

from gcs.evaluation.report import SimParams
from gcs.planning.altitude import FLIGHT_ALTITUDE_M, Layers
from gcs.station.membership import ADMIT_AFTER_S, LossPolicy
from gcs.station.pilots.handshake import READY_TIMEOUT_S
from protocol.geodetic import DEFAULT_ORIGIN, Origin
from protocol.mavlink import DEFAULT_SLOT_RATE, LOST_AFTER_S
from vehicle_sim.battery import LAND_BELOW
from vehicle_sim.fence import Fence
from vehicle_sim.rates import setpoint_period_for

BATTERY_MIN = 30.0
"""A vehicle with less charge (per cent) does not start the flight."""
BATTERY_RETURN = 25.0
"""A member with less charge (per cent) flies home and lands."""


@dataclass(frozen=True)
class StationConfig:
    """vehicles: how many fly (the lowest system ids heard); wait_s: stop gathering them after
    this long and fly with those ready if they are at least min_vehicles, else give up (None:
    wait forever); retry_s: lockstep re-sends a tick this often to a vehicle whose answer is
    missing; on_loss: what a lost flying vehicle does to the run; min_vehicles: fewer ready or
    left ends the run (None: the smallest swarm every formation of the scenario allows);
    admit_after_s: steady time before a vehicle that joins or comes back is admitted; origin:
    the geodetic point of the local plane it plans in (GLOBAL_POSITION_INT is converted around
    it); seed: the run's, for the sensing noise of the vehicles whose rule it hosts; altitude:
    the vehicles' flight altitude above their homes (the lowest of `altitude_layers` layers
    `altitude_step` apart: `layers`); ready_timeout_s: a stock autopilot not flying at it this
    long after it was found is left out, and one not landed this long after the end of the run
    is given up; groups: vehicle ids by name, for the operator's
    commands; wait_for_operator: fly nothing until the operator's `start`; fence: the plan must
    stay inside it (None: no fence of the station's; the vehicles keep their arena);
    battery_land: a member whose battery reports less (per cent) is landed and left out;
    battery_return: a member whose battery reports less leaves and flies home (then lands);
    battery_min: a vehicle reporting less before the first plan is left out (pre-flight)."""

    vehicles: int
    sim: SimParams = field(default_factory=SimParams)
    lockstep: bool = False
    slot_rate: float = DEFAULT_SLOT_RATE
    lost_after_s: float = LOST_AFTER_S
    wait_s: float | None = None
    retry_s: float = 0.25
    on_loss: LossPolicy = LossPolicy.REPLAN
    min_vehicles: int | None = None
    admit_after_s: float = ADMIT_AFTER_S
    origin: Origin = DEFAULT_ORIGIN
    seed: int = 0
    altitude: float = FLIGHT_ALTITUDE_M
    altitude_step: float = 0.0
    altitude_layers: int = 1
    ready_timeout_s: float = READY_TIMEOUT_S
    groups: dict[str, tuple[int, ...]] = field(default_factory=dict)
    wait_for_operator: bool = False
    fence: Fence | None = None
    battery_land: float = LAND_BELOW * 100
    battery_return: float = BATTERY_RETURN
    battery_min: float = BATTERY_MIN

    @property
    def layers(self) -> Layers:
        """Each vehicle's flight altitude: `altitude`, in `altitude_layers` layers
        `altitude_step` apart."""
        return Layers(self.altitude, self.altitude_step, self.altitude_layers)

    @property
    def order_period_s(self) -> float:
        """Orders are re-sent this often: setpoints streamed, FORMATION_FOLLOW until
        acknowledged; less often in a larger swarm, whose vehicles wait longer for a setpoint
        (`vehicle_sim.rates.setpoint_period_for`)."""
        return setpoint_period_for(self.vehicles)
