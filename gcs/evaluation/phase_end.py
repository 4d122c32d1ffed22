"""When a phase has ended: the one rule the batch simulator and the station both fly by."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gcs.evaluation.report import SimParams
from gcs.planning.plan import Phase, approached


@dataclass(frozen=True)
class PhaseEnd:
    """A phase ends once it has been calm for `params.hold` slots in a row (it is reached), or
    after `params.max_slots` (given up). A slot is calm when every vehicle says it settled in its
    innermost ring, or when the swarm has approached an approach phase's goal."""

    phase: Phase
    params: SimParams
    slots: int = 0
    calm: int = 0
    """The calm slots in a row up to now."""

    def after(self, settled: bool, positions: np.ndarray) -> PhaseEnd:
        """The judge after one more slot, which ended with the swarm at `positions`."""
        there = approached(self.phase, positions, self.params.rule.ring_width)
        calm = self.calm + 1 if settled or there else 0
        return dataclasses.replace(self, slots=self.slots + 1, calm=calm)

    @property
    def reached(self) -> bool:
        return self.calm >= self.params.hold

    @property
    def ended(self) -> bool:
        return self.reached or self.slots >= self.params.max_slots
