"""Scenarios: a sequence of conversions flown one after another (paper section VIII.A), and,
for the station, the operator's commands and waits between them."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gcs.planning import formations
from gcs.planning.modes import MODES, Mode, PhaseKind
from gcs.planning.plan import Phase, form_phase, plan_conversion
from protocol.errors import InputError
from vehicle_sim import paper


@dataclass(frozen=True)
class Step:
    """One conversion: to `formation` (a shape name or slots file) in `mode`; in leader mode
    the followers follow `tree`; area: the formation's (None: the scenario's)."""

    formation: str
    mode: Mode = Mode.CENTER
    center: tuple[float, float] | None = None
    leader: int | None = None
    d0: float | None = None
    tree: formations.Tree = formations.Tree.STAR
    area: float | None = None


@dataclass(frozen=True)
class Command:
    """An operator's command given by the scenario, as its request reads (`gcs.control.requests`
    checks it; the batch simulator flies only the conversions)."""

    request: dict


@dataclass(frozen=True)
class Wait:
    """The scenario waits this long, the swarm as it is, before its next step."""

    seconds: float


Item = Step | Command | Wait


@dataclass(frozen=True)
class Scenario:
    """Steps flown by a swarm of `vehicles` in `area`; checked whole when made (InputError
    naming the step): every step's formation can be made for the swarm and its leader, an index
    of a robot, is one of it."""

    name: str
    vehicles: int
    area: float
    steps: tuple[Item, ...]

    @property
    def conversions(self) -> tuple[Step, ...]:
        return tuple(step for step in self.steps if isinstance(step, Step))

    def __post_init__(self) -> None:
        for number, step in enumerate(self.steps, 1):
            if not isinstance(step, Step):
                continue
            where = f"scenario {self.name} step {number}"
            try:
                self.formation(step)
            except InputError as exc:
                raise InputError(f"{where}: {exc}") from None
            leader = step.leader
            if leader is not None and not (isinstance(leader, int) and 0 <= leader < self.vehicles):
                raise InputError(
                    f"{where}: leader must be a robot index 0 to {self.vehicles - 1}, got {leader}"
                )

    def formation(self, step: Step) -> formations.Formation:
        return formations.make(step.formation, self.vehicles, step.area or self.area)

    def with_tree(self, tree: formations.Tree) -> Scenario:
        """The same steps, their leader-mode followers following `tree`."""
        steps = (replace(s, tree=tree) if isinstance(s, Step) else s for s in self.steps)
        return replace(self, steps=tuple(steps))


def phases_of(
    step: Step, formation: formations.Formation, reported: Callable[[], np.ndarray]
) -> Iterator[Phase]:
    """The phases of one conversion, as `gcs.evaluation.batch_simulator.simulate_conversion`
    flies them: the plan from the reported positions, an approach phase as planned, every forming
    phase planned again from the positions reported when it starts."""
    center = None if step.center is None else np.array(step.center)
    plan = plan_conversion(
        reported(), formation, step.mode, center, step.leader, step.d0, step.tree
    )
    for planned in plan.phases:
        if planned.kind == PhaseKind.APPROACH:
            yield planned
        else:
            yield form_phase(
                reported(), formation, planned.kind, step.tree, center=center, leader=step.leader
            )


def paper_scenario(n: int = paper.VEHICLES) -> Scenario:
    """The paper's scenario for n vehicles at the paper's density: its area and far center scaled
    to n (`vehicle_sim.paper`); at 15 vehicles, the paper's own."""
    return Scenario(
        "paper",
        n,
        paper.area_for(n),
        (
            Step("square", Mode.LEADER),
            Step("circle", Mode.CENTER),
            Step("triangle", Mode.CENTER),
            Step("circle", Mode.CENTER, center=paper.far_center_for(n)),
        ),
    )


PAPER = paper_scenario()


def _item(entry: object, where: str) -> Item:
    """A step: a conversion, {"command": ...} (an operator's command) or {"wait": seconds}."""
    if isinstance(entry, dict) and isinstance(entry.get("command"), str):
        return Command(entry)
    if isinstance(entry, dict) and "wait" in entry:
        seconds = entry["wait"]
        if set(entry) != {"wait"} or not isinstance(seconds, (int, float)) or not seconds > 0:
            raise InputError(f'{where}: a wait is {{"wait": SECONDS}}, a number > 0')
        return Wait(float(seconds))
    return _step(entry, where)


def _step(entry: dict, where: str) -> Step:
    if not isinstance(entry, dict) or "formation" not in entry:
        raise InputError(f"{where}: every step needs a 'formation', a 'command' or a 'wait'")
    unknown = set(entry) - {"formation", "mode", "center", "leader", "d0", "tree"}
    if unknown:
        raise InputError(f"{where}: unknown step keys {sorted(unknown)}")
    mode = entry.get("mode", Mode.CENTER)
    if mode not in MODES:
        raise InputError(f"{where}: mode must be one of {', '.join(MODES)}, got {mode!r}")
    center = entry.get("center")
    if center is not None:
        center = np.asarray(center, dtype=float)
        if center.shape != (2,) or not np.isfinite(center).all():
            raise InputError(f"{where}: center must be [x, y]")
        center = (float(center[0]), float(center[1]))
    try:
        tree = formations.check_tree(entry.get("tree", formations.Tree.STAR))
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    return Step(entry["formation"], Mode(mode), center, entry.get("leader"), entry.get("d0"), tree)


def load_scenario(path: str | Path) -> Scenario:
    """A scenario from JSON: {"vehicles": N, "area": S, "steps": [{"formation": ..., "mode": ...,
    "center": [x, y], "leader": i, "d0": d, "tree": "star" or "paper"}, {"command": "hold", ...},
    {"wait": 10}, ...]} (docs/processes.md#the-operators-commands)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read scenario {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path.name}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict) or not isinstance(data.get("steps"), list) or not data["steps"]:
        raise InputError(f"{path.name}: a scenario needs a non-empty 'steps' list")
    steps = tuple(
        _item(entry, f"{path.name} step {i + 1}") for i, entry in enumerate(data["steps"])
    )
    if not any(isinstance(step, Step) for step in steps):
        raise InputError(f"{path.name}: a scenario needs at least one formation step")
    vehicles, area = data.get("vehicles", PAPER.vehicles), data.get("area", PAPER.area)
    if not isinstance(vehicles, int) or vehicles < 2:
        raise InputError(f"{path.name}: vehicles must be an integer >= 2")
    if not isinstance(area, (int, float)) or not area > 0:
        raise InputError(f"{path.name}: area must be a positive number")
    return Scenario(path.stem, vehicles, float(area), steps)


def scenario_named(name: str) -> Scenario:
    """The built-in `paper` scenario, or one from a JSON file."""
    return PAPER if name == "paper" else load_scenario(name)
