"""A vehicle's battery: a charge drained for every second armed (hovering costs what it costs
whether or not the vehicle moves) and every metre flown, each vehicle's a little different (a
seeded spread, as no two packs are the same), read as SYS_STATUS and BATTERY_STATUS give it: a
percentage, a voltage and the charge used. Pure: no clocks (the caller says how long)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from protocol.errors import InputError

CAPACITY_MAH = 5000.0
"""A 4S 5000 mAh pack, common on a 5 kg quadrotor."""
FULL_V, EMPTY_V = 16.8, 13.2
"""A 4S LiPo's voltage full and empty (4.2 and 3.3 V a cell)."""
LAND_BELOW = 0.10
"""Below this charge a vehicle lands where it is, and does not arm again."""


@dataclass(frozen=True)
class BatteryParams:
    """endurance_s: seconds armed on a full charge, not moving; range_m: metres flown on a full
    charge, beside the hovering; spread: how much packs differ (each vehicle's endurance and
    range within this share of the given, its start charge within it of `start`); start: the
    charge at boot (0 to 1); seed: the spread's; land_below: the charge under which it lands
    where it is and does not arm again."""

    endurance_s: float = 1200.0
    range_m: float = 20000.0
    spread: float = 0.05
    start: float = 1.0
    seed: int = 0
    land_below: float = LAND_BELOW

    def __post_init__(self) -> None:
        for name, value in (("endurance", self.endurance_s), ("range", self.range_m)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"--battery-{name} must be > 0, got {value}")
        if not (math.isfinite(self.spread) and 0 <= self.spread < 1):
            raise InputError(f"--battery-spread must be in [0, 1), got {self.spread}")
        if not (math.isfinite(self.start) and 0 < self.start <= 1):
            raise InputError(f"battery start charge must be in (0, 1], got {self.start}")
        if not (math.isfinite(self.land_below) and 0 <= self.land_below < 1):
            raise InputError(f"battery landing charge must be in [0, 1), got {self.land_below}")


@dataclass(frozen=True)
class Battery:
    """charge: what is left, 0 to 1; per_s and per_m: what a second armed and a metre flown
    cost."""

    charge: float
    per_s: float
    per_m: float
    land_below: float = LAND_BELOW

    @property
    def low(self) -> bool:
        """Too low to fly on: it lands, and does not arm again."""
        return self.charge < self.land_below

    @property
    def percent(self) -> int:
        """SYS_STATUS.battery_remaining: whole per cents left (under LAND_BELOW is under 10)."""
        return math.floor(self.charge * 100)

    @property
    def voltage_mv(self) -> int:
        """The pack's voltage, straight from full to empty with the charge."""
        return round((EMPTY_V + (FULL_V - EMPTY_V) * self.charge) * 1000)

    @property
    def consumed_mah(self) -> int:
        return round((1.0 - self.charge) * CAPACITY_MAH)


def battery_for(params: BatteryParams, vehicle_id: int) -> Battery:
    """A vehicle's pack: the same for the same seed and vehicle, different between vehicles."""
    rng = np.random.default_rng([params.seed, vehicle_id, 0xBA77])
    endurance, reach, start = 1.0 + params.spread * rng.uniform(-1.0, 1.0, 3)
    charge = min(1.0, params.start * start)
    per_s, per_m = 1.0 / (params.endurance_s * endurance), 1.0 / (params.range_m * reach)
    return Battery(float(charge), float(per_s), float(per_m), params.land_below)


def drained(battery: Battery, seconds: float, metres: float) -> Battery:
    """The battery after `seconds` armed, `metres` of them flown."""
    used = battery.per_s * seconds + battery.per_m * metres
    return replace(battery, charge=max(0.0, battery.charge - used))
