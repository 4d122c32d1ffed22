"""The messages the station sends for a phase's orders (FORMATION_FOLLOW in leader mode,
standard position setpoints otherwise), and whether a vehicle pursues the one it was sent."""

from __future__ import annotations

from collections.abc import Sequence

from gcs.planning.modes import PhaseKind
from gcs.planning.orders import Orders
from gcs.planning.plan import Phase
from gcs.station.swarm import Tracked
from protocol.mavlink import (
    VEHICLE_COMPID,
    MAVLinkMessage,
    StateFlag,
    VehicleId,
    dialect,
    network_of,
)
from protocol.messages import position_target


def order_messages(
    phase: Phase, orders: Orders, members: Sequence[VehicleId], number: int
) -> list[MAVLinkMessage]:
    """One message per vehicle (robot i is vehicle members[i], a swarm-wide id): in leader mode
    FORMATION_FOLLOW of phase `number` (reference 0 for the leader's absolute goal), else
    SET_POSITION_TARGET_LOCAL_NED."""
    messages = []
    for i, member in enumerate(members):
        sysid = network_of(member)[1]
        x, y = (float(v) for v in orders.target[i])
        if phase.kind == PhaseKind.LEADER:
            reference = orders.reference[i]
            network, system = network_of(members[reference]) if reference >= 0 else (0, 0)
            messages.append(
                dialect.MAVLink_formation_follow_message(
                    sysid, VEHICLE_COMPID, number, system, x, y, network
                )
            )
        else:
            messages.append(position_target(sysid, x, y))
    return messages


def is_follow(order: MAVLinkMessage) -> bool:
    return order.get_type() == "FORMATION_FOLLOW"


def acknowledged(vehicle: Tracked, order: MAVLinkMessage) -> bool:
    """Whether the vehicle pursues this order, by its state and the setpoint it confirmed."""
    return pursues(vehicle.state, vehicle.target, order)


def pursues(
    state: MAVLinkMessage | None, confirmed: tuple[float, float] | None, order: MAVLinkMessage
) -> bool:
    """Whether a vehicle with this state pursues this order: a FORMATION_FOLLOW's phase is in
    its state; a setpoint it confirmed by POSITION_TARGET_LOCAL_NED while following nothing
    (phase 0)."""
    if state is None:
        return False
    if is_follow(order):
        return state.phase == order.phase
    return (
        state.phase == 0
        and bool(state.flags & StateFlag.HAS_GOAL)
        and confirmed == (order.x, order.y)
    )
