"""The phase a station flies (`Flight`): its orders to each member, the figures it tallies, what
the observer is told of it; and what flying it gave (`PhaseResult`)."""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np

from gcs.evaluation.report import PhaseReport, PhaseTally
from gcs.planning.orders import Orders, RobotIndex, goals
from gcs.planning.plan import Phase
from gcs.station.events import PlanComputed
from gcs.station.membership import leader_of
from gcs.station.messages import order_messages
from gcs.station.observer import Point
from gcs.station.pilots import Pilots
from gcs.station.swarm import is_pending
from protocol.mavlink import MAVLinkMessage, VehicleId


@dataclass(frozen=True)
class PhaseResult:
    """vehicles: how many flew it; interrupted: it ended early because vehicles were lost or
    admitted (it was planned again for the new swarm)."""

    report: PhaseReport
    wall_s: float
    vehicles: int
    interrupted: bool = False

    def as_dict(self) -> dict:
        return {
            "name": self.report.name,
            "wall_s": self.wall_s,
            "vehicles": self.vehicles,
            "interrupted": self.interrupted,
        } | self.report.as_dict()


@dataclass
class Flight:
    """Phase `number` flown by `members` (robot i is members[i]): each one's order and when it
    was last sent, and the tally."""

    number: int
    phase: Phase
    orders: Orders
    members: list[VehicleId]
    messages: list[MAVLinkMessage]
    tally: PhaseTally
    sent_s: list[float]
    counted: dict[VehicleId, int]
    """The last slot whose move was added to the tally, by vehicle: moves decided before the
    phase began (or repeated answers) are not the phase's."""

    @staticmethod
    def start(
        number: int,
        phase: Phase,
        orders: Orders,
        members: list[VehicleId],
        states: list[MAVLinkMessage],
    ) -> Flight:
        """The flight of a phase whose members last reported these states."""
        messages = order_messages(phase, orders, members, number)
        return Flight(
            number,
            phase,
            orders,
            members,
            messages,
            PhaseTally.start(len(members)),
            [-np.inf] * len(messages),
            {
                s: state.slot - 1 if is_pending(state) else state.slot
                for s, state in zip(members, states, strict=True)
            },
        )

    def flying(self, lost: Collection[VehicleId]) -> list[tuple[VehicleId, MAVLinkMessage]]:
        """Each member's order, but the lost ones'."""
        pairs = zip(self.members, self.messages, strict=True)
        return [(s, m) for s, m in pairs if s not in lost]

    def acknowledged(self, pilots: Pilots, lost: Collection[VehicleId]) -> bool:
        """Whether every member not lost pursues its order."""
        return all(pilots.acknowledged(s, m) for s, m in self.flying(lost))

    def moved(self, key: VehicleId, robot: RobotIndex, state: MAVLinkMessage) -> None:
        """A member's decision: its move counted once, if it is the phase's."""
        if is_pending(state) or state.slot <= self.counted[key]:
            return
        self.counted[key] = state.slot
        self.tally.moved(robot, float(np.hypot(state.next_x - state.x, state.next_y - state.y)))

    def plan(self) -> PlanComputed:
        """The plan as the observer is told it."""
        arrangement = self.phase.arrangement
        leader = leader_of(self.phase, self.orders)
        center = None if arrangement is None else arrangement.center
        return PlanComputed(
            self.number,
            self.phase.name,
            self.phase.kind,
            float(self.phase.estimated_cost),
            None if leader is None else self.members[leader],
            None if center is None else [float(v) for v in center],
            {s: [float(v) for v in g] for s, g in zip(self.members, self.phase.goals, strict=True)},
        )

    def scene(
        self, positions: np.ndarray
    ) -> tuple[dict[VehicleId, Point], dict[VehicleId, Point], list[Point], dict]:
        """The slot's scene for the observer: positions and goals by vehicle, the formation's
        slots, each follower's reference."""
        current = goals(self.orders, positions)
        members = self.members
        references = {members[i]: members[r] for i, r in enumerate(self.orders.reference) if r >= 0}
        return (
            {s: (float(p[0]), float(p[1])) for s, p in zip(members, positions, strict=True)},
            {s: (float(g[0]), float(g[1])) for s, g in zip(members, current, strict=True)},
            [(float(x), float(y)) for x, y in self.phase.goals],
            references,
        )
