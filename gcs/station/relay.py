"""Who hears whom: the station relays each vehicle's FORMATION_STATE to the vehicles that sense
it (within the rule's sensing radius of one another) and to its followers, each through its own
pilot (`gcs.station.pilots`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from gcs.evaluation.neighbours import neighbours
from gcs.planning.orders import Orders
from gcs.station.pilots import Pilots
from protocol.mavlink import MAVLinkMessage, VehicleId


class Relay:
    """The receivers of each member's state, routed from the swarm's positions and orders."""

    def __init__(self, radius: float, pilots: Pilots, clock: Callable[[], float]) -> None:
        self._radius, self._pilots, self._clock = radius, pilots, clock
        self._receivers: dict[VehicleId, list[VehicleId]] = {}

    def route(
        self,
        members: Sequence[VehicleId],
        orders: Orders,
        positions: np.ndarray,
        homing: Sequence[VehicleId] = (),
        homing_at: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Who gets whose states from now on: its neighbours (it is theirs) and its followers;
        returns the members' neighbours among themselves (`gcs.evaluation.neighbours`). The
        vehicles flying home (at homing_at) sense and are sensed as members are, and follow no
        one."""
        everyone = [*members, *homing]
        at = positions if not homing else np.vstack([positions, homing_at])
        index, present = neighbours(at, self._radius)
        followers: dict[int, list[int]] = {}
        for i, reference in enumerate(orders.reference):
            if reference >= 0:
                followers.setdefault(int(reference), []).append(i)
        self._receivers = {
            key: [everyone[i] for i in {*index[j][present[j]], *followers.get(j, ())}]
            for j, key in enumerate(everyone)
        }
        return (index, present) if not homing else neighbours(positions, self._radius)

    def relay(self, sender: VehicleId, state: MAVLinkMessage) -> None:
        """A vehicle's state to the vehicles that get it."""
        self._pilots.relay(state, sender, self._receivers.get(sender, []), self._clock())
