"""The follower rule's parameters, defaulting to the paper's illustration (section VIII.A)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from protocol.errors import InputError


@dataclass(frozen=True)
class RuleParams:
    """Parameters of the polar-partition rule and of the noisy sensing.

    radius: R, the radius of the disc R_m around the goal (eq 8); rings: n_r, the number of
    rings of R_m, so b = log2(n_r) bits (eq 22); sectors: n_theta; u_max: the largest move in
    one time slot; safety: a move is unsafe when it ends closer than this to another vehicle
    (plus u_max to a vehicle with the right of way, which may move too); measurements: n, the
    distance samples per slot; sigma: their standard deviation (eq 20, 21); bearing_sigma: the
    bearing samples' standard deviation (radians); l0: the prior's radius for the bound (eq 18);
    latch: a vehicle with a fixed goal stops for good once it senses itself in the innermost ring
    (eq 12 taken literally, the paper's model of the bias); without it, it keeps sensing and
    steps back in if a later estimate puts it outside (lower bias); stale_slots: a neighbour's or
    reference's state older than this many slots is too stale to steer by, and the vehicle waits
    while it could be within reach (docs/follower-rule.md#stale-states); give_way: within this
    distance of a higher id a vehicle steps at most a ring width, and a vehicle that would wait
    keeps only safety plus a ring width from a lower id this near that has not arrived, or else
    backs off a ring width from it; 0: never (docs/follower-rule.md#giving-way).
    """

    radius: float = 300.0
    rings: int = 128
    sectors: int = 32
    u_max: float = 5.0
    safety: float = 5.0
    measurements: int = 10
    sigma: float = 1.0
    bearing_sigma: float = 0.05
    l0: float = 120.0
    latch: bool = False
    stale_slots: int = 3
    give_way: float = 10.0

    def __post_init__(self) -> None:
        checks = [
            (self.radius > 0, f"R (radius) must be > 0, got {self.radius}"),
            (self.rings >= 2, f"b must be >= 1 bit (rings >= 2), got {self.rings} rings"),
            (self.sectors >= 3, f"sectors must be >= 3, got {self.sectors}"),
            (self.u_max > 0, f"U_max must be > 0, got {self.u_max}"),
            (self.safety >= 0, f"safety distance must be >= 0, got {self.safety}"),
            (self.measurements >= 1, f"measurements n must be >= 1, got {self.measurements}"),
            (self.sigma >= 0, f"sigma must be >= 0, got {self.sigma}"),
            (self.bearing_sigma >= 0, f"bearing sigma must be >= 0, got {self.bearing_sigma}"),
            (0 < self.l0 < self.radius, f"l0 must be in (0, R={self.radius}), got {self.l0}"),
            (self.stale_slots >= 0, f"stale slots must be >= 0, got {self.stale_slots}"),
            (self.give_way >= 0, f"give way must be >= 0, got {self.give_way}"),
        ]
        for value in (getattr(self, f.name) for f in fields(self)):
            if not math.isfinite(value):
                raise InputError(f"rule parameters must be finite, got {value}")
        for ok, message in checks:
            if not ok:
                raise InputError(message)

    @property
    def ring_width(self) -> float:
        return self.radius / self.rings

    @property
    def bits(self) -> float:
        """b = log2(n_r) (eq 22)."""
        return math.log2(self.rings)


def sensing_radius(params: RuleParams) -> float:
    """How far a robot looks for neighbours, and the GCS relays states: twice the reach of a
    step's safety check (safety + 2 U_max) plus ten standard deviations of the range error."""
    reach = params.safety + 2 * params.u_max
    return 2 * reach + 10 * params.sigma / math.sqrt(params.measurements)
