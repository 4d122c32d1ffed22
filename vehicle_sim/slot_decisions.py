"""Many vehicles' slot decisions in one call of the follower rule (`decide_together`): a fleet
in one process, or the hosted models of a station, each moving as it would alone."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from protocol.mavlink import MAVLinkMessage
from vehicle_sim.follower_rule import Neighbours, slot_moves

if TYPE_CHECKING:
    from vehicle_sim.vehicle import Vehicle


def decide_together(vehicles: Sequence[Vehicle], now: float) -> list[MAVLinkMessage]:
    """Every vehicle's decision for its slot, the rule called once for all that consult it (once
    per slot, seed and rule parameters they share; it is elementwise over vehicles, so each
    vehicle moves as it would alone); returns their FORMATION_STATEs, in order."""
    inputs = [vehicle.slot_inputs(now) for vehicle in vehicles]
    moves, arrived = np.zeros((len(vehicles), 2)), np.zeros(len(vehicles), bool)
    groups: defaultdict[tuple, list[int]] = defaultdict(list)
    for i, (vehicle, given) in enumerate(zip(vehicles, inputs, strict=True)):
        if given.goal is not None:
            groups[vehicle.slot, vehicle.config.seed, vehicle.config.rule].append(i)
    for (slot, seed, rule), members in groups.items():
        moves[members], arrived[members] = slot_moves(
            np.array([vehicles[i].config.vehicle_id for i in members]),
            np.array([vehicles[i].position for i in members]),
            np.array([inputs[i].goal for i in members]),
            _stacked([inputs[i].neighbours for i in members]),
            slot=slot,
            seed=seed,
            params=rule,
            held=np.array([inputs[i].held for i in members]),
        )
    return [
        vehicle.conclude(given, moves[i], bool(arrived[i]))
        for i, (vehicle, given) in enumerate(zip(vehicles, inputs, strict=True))
    ]


def _stacked(rows: Sequence[Neighbours]) -> Neighbours:
    """Several vehicles' neighbours (one row each) as one Neighbours, padded to the longest with
    absent entries."""
    k = max(row.ids.shape[1] for row in rows)

    def column(name: str) -> np.ndarray:
        arrays = [getattr(row, name) for row in rows]
        return np.concatenate(
            [np.pad(a, [(0, 0), (0, k - a.shape[1])] + [(0, 0)] * (a.ndim - 2)) for a in arrays]
        )

    return Neighbours(
        *(column(name) for name in ("ids", "positions", "present", "arrived", "ages"))
    )
