"""How a phase is flown and judged (`SimParams`), its figures (`PhaseReport`) and their tally
as the slots go by.

The batch simulator tallies true positions, the GCS the positions the vehicles report; both use
these definitions: practical cost = sum over vehicles of the squared length of the path flown,
formation bias = mean distance to the final goals (eq 13, 14), min_separation = smallest
distance between two vehicles, collisions = distinct pairs closer than the collision distance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import numpy as np
from scipy.spatial import cKDTree

from protocol.errors import InputError
from vehicle_sim.params import RuleParams


@dataclass(frozen=True)
class SimParams:
    """rule: the follower rule's parameters; collision_distance: closer than this counts as a
    collision; max_slots: a phase not reached by then is given up; hold: slots every vehicle must
    stay in its innermost ring for the formation to count as reached; state_loss: the batch
    simulator's probability that a state relayed to a vehicle is lost (each receiver, sender and
    slot independently)."""

    rule: RuleParams = field(default_factory=RuleParams)
    collision_distance: float = 1.0
    max_slots: int = 3000
    hold: int = 3
    state_loss: float = 0.0

    def __post_init__(self) -> None:
        if not self.collision_distance >= 0:
            raise InputError(f"collision distance must be >= 0, got {self.collision_distance}")
        if self.max_slots < 1 or self.hold < 1:
            raise InputError("max_slots and hold must be at least 1")
        if not 0 <= self.state_loss < 1:
            raise InputError(f"state loss must be in [0, 1), got {self.state_loss}")


@dataclass(frozen=True)
class PhaseReport:
    """One phase's figures, under the names every report of the project uses."""

    name: str
    estimated_cost: float
    practical_cost: float
    formation_bias: float
    slots: int
    min_separation: float
    collisions: int
    reached: bool

    def as_dict(self) -> dict:
        return asdict(self)


REPORT_NAMES = tuple(f.name for f in fields(PhaseReport) if f.name != "name")


def close_pairs(
    offsets: np.ndarray, index: np.ndarray, present: np.ndarray, distance: float
) -> tuple[float, set[tuple[int, int]]]:
    """Smallest distance among neighbour pairs, and the pairs (i < j) closer than `distance`.

    offsets (n, k, 2): from each robot to its neighbours index (n, k); present masks padding.
    """
    gap = np.where(present, np.linalg.norm(offsets, axis=-1), np.inf)
    smallest = float(gap.min()) if gap.size else np.inf
    pairs = {
        (int(min(i, index[i, j])), int(max(i, index[i, j])))
        for i, j in zip(*np.nonzero(gap < distance), strict=True)
    }
    return smallest, pairs


def exact_min_separation(positions: np.ndarray) -> float:
    """Smallest distance between any two robots (inf for fewer than two)."""
    if len(positions) < 2:
        return float("inf")
    distance, _ = cKDTree(positions).query(positions, k=2)
    return float(distance[:, 1].min())


@dataclass
class PhaseTally:
    """Path lengths, smallest separation and colliding pairs of one phase so far."""

    path_length: np.ndarray
    min_separation: float = np.inf
    collided: set[tuple[int, int]] = field(default_factory=set)

    @classmethod
    def start(cls, n: int) -> PhaseTally:
        return cls(np.zeros(n))

    def observe(
        self, positions: np.ndarray, index: np.ndarray, present: np.ndarray, collision: float
    ) -> None:
        """One slot's positions, with each robot's neighbours (as `gcs.evaluation.neighbours`)."""
        offsets = positions[index] - positions[:, None, :]
        smallest, pairs = close_pairs(offsets, index, present, collision)
        self.min_separation = min(self.min_separation, smallest)
        self.collided |= pairs

    def moved(self, robot: int, distance: float) -> None:
        self.path_length[robot] += distance

    def report(
        self,
        name: str,
        estimated_cost: float,
        final: np.ndarray,
        final_goals: np.ndarray,
        slots: int,
        reached: bool,
    ) -> PhaseReport:
        """The PhaseReport: practical cost = sum of squared path lengths, formation bias = mean
        distance to the final goals (eq 13, 14)."""
        separation = self.min_separation
        if not np.isfinite(separation):
            separation = exact_min_separation(final)
        return PhaseReport(
            name=name,
            estimated_cost=float(estimated_cost),
            practical_cost=float(np.sum(self.path_length**2)),
            formation_bias=float(np.mean(np.linalg.norm(final - final_goals, axis=1))),
            slots=slots,
            min_separation=float(separation),
            collisions=len(self.collided),
            reached=reached,
        )


def conversion_figures(reports: list[PhaseReport]) -> dict:
    """The whole conversion under the report names: costs and slots add up over the phases."""
    return {
        "estimated_cost": sum(r.estimated_cost for r in reports),
        "practical_cost": sum(r.practical_cost for r in reports),
        "formation_bias": reports[-1].formation_bias,
        "slots": sum(r.slots for r in reports),
        "min_separation": min(r.min_separation for r in reports),
        "collisions": sum(r.collisions for r in reports),
        "reached": all(r.reached for r in reports),
    }
