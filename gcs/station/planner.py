"""The phases the station flies for each item of its agenda (`Planner`): a conversion's, planned
for the swarm as it is when the first is asked for, or the return home's."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator

import numpy as np

from gcs.planning import formations
from gcs.planning.fenced import scenario_problem
from gcs.planning.modes import PhaseKind
from gcs.planning.plan import return_phase
from gcs.planning.scenario import Scenario, Step, phases_of
from gcs.station.agenda import Agenda, Item, ReturnHome
from gcs.station.roster import Planned, Roster
from protocol.mavlink import VehicleId


class Planner:
    """The station's: its roster, its agenda (whose area the formations have unless a step
    names another) and the members' positions as they report them (`reported`)."""

    def __init__(self, roster: Roster, agenda: Agenda, reported: Callable[[], np.ndarray]) -> None:
        self.roster, self.agenda, self._reported = roster, agenda, reported

    def leader(self, item: Item) -> VehicleId | None:
        """The item's leader by vehicle id (a step names it by robot index): it leads while it
        flies, however the swarm changes."""
        if not isinstance(item, Step) or item.leader is None:
            return None
        return self.roster.members[item.leader]

    def phases(self, item: Item, leader: VehicleId | None, done: set[str]) -> Iterator[Planned]:
        """The item's phases whose kind is not done yet."""
        if isinstance(item, ReturnHome):
            if PhaseKind.RETURN not in done:
                yield self._return_home()
            return
        members = self.roster.members
        formation = formations.make(item.formation, len(members), item.area or self.agenda.area)
        index = self.roster.robot.get(leader)
        for phase in phases_of(dataclasses.replace(item, leader=index), formation, self._reported):
            if phase.kind not in done:
                yield Planned(phase, formation)

    def outside_fence(self, scenario: Scenario) -> str | None:
        """How the scenario, planned from where the members are, leaves the station's fence."""
        fence = self.roster.config.fence
        return None if fence is None else scenario_problem(fence, self._reported(), scenario)

    def _return_home(self) -> Planned:
        """Every member back to where it joined the swarm (`Roster.homes`)."""
        homes = np.array([self.roster.homes[key] for key in self.roster.members])
        phase = return_phase(self._reported(), homes)
        return Planned(phase, formations.Formation("home", homes - homes.mean(axis=0), 0))
