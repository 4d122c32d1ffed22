"""What the station flies next: the scenario's steps (conversions, the operator's commands it
gives, waits), changed by the operator as it flies (`Agenda`). A conversion the operator asks
for, a skip, a return home or an abort ends the step being flown at its next slot; a pause waits
between steps; a station started waiting for the operator flies nothing until `start`."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

from gcs.control.requests import parse_request
from gcs.planning.scenario import Command, Scenario, Step, Wait
from protocol.errors import InputError


@dataclass(frozen=True)
class ReturnHome:
    """Every vehicle back to its home, then all of them landed."""


Item = Step | Command | Wait | ReturnHome


def check_commands(scenario: Scenario) -> None:
    """Every command a scenario gives, checked before anything flies (InputError naming it)."""
    for number, step in enumerate(scenario.steps, 1):
        if isinstance(step, Command):
            try:
                parse_request(step.request)
            except InputError as exc:
                raise InputError(f"scenario {scenario.name} step {number}: {exc}") from None


class Agenda:
    """The items still to fly, in order."""

    def __init__(self, started: bool = True) -> None:
        self._items: deque[Item] = deque()
        self.area = 0.0
        """The scenario's: the operator's conversions have it unless they name another."""
        self.started = started
        self.paused = False
        self.interrupted: str | None = None
        """Why the item being flown must end now (None: it flies on)."""
        self.land_all = False
        """Once the items are flown, every vehicle lands (not only the stock autopilots)."""

    def load(self, steps: Iterable[Item], area: float) -> None:
        """The scenario's steps, flown in the scenario's area."""
        self._items, self.area = deque(steps), area

    def next_item(self) -> Item | None:
        """The next item to fly (None: the scenario is over); the interruption is done with."""
        self.interrupted = None
        return self._items.popleft() if self._items else None

    @property
    def waiting(self) -> bool:
        """Whether the next item must wait for the operator (not started, or paused)."""
        return not self.started or (self.paused and self.interrupted is None)

    @property
    def state(self) -> str:
        """What the scenario does, as the operator reads it."""
        if not self.started:
            return "waiting for start"
        if self.interrupted == "abort":
            return "aborted"
        return "paused" if self.paused else "flying"

    def convert(self, step: Step) -> None:
        """Fly this step now, then go on with the scenario after the step it interrupts."""
        self._items.appendleft(step)
        self.started, self.paused, self.interrupted = True, False, "convert"

    def skip(self) -> None:
        """The step flying is given up (or, paused between steps, the next one flies)."""
        self.paused, self.interrupted = False, "next"

    def return_home(self) -> None:
        """The scenario is given up for the return home and the landing."""
        self._items = deque([ReturnHome()])
        self.started, self.paused, self.interrupted, self.land_all = True, False, "return", True

    def abort(self) -> None:
        self._items.clear()
        self.started, self.paused, self.interrupted = True, False, "abort"
