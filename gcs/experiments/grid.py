"""The grid of a sweep: `--vary NAME=VALUES` over the options of `formation simulate` that set
the scene, the follower rule, the sensing and how a phase is judged, every point resolved into
the Setting its trials fly.

VALUES is a list (`1,2,4`) or a range FIRST:LAST:COUNT (`0.5:4:8`: 8 values evenly spaced from
0.5 to 4, both ends included). A value goes through its option's own type and choices, a point
through the validation `formation simulate` does (the formation, RuleParams, SimParams), so a
new option of `gcs.options.add_scene_options` or `add_sim_options` can be varied as soon as it
exists.
"""

from __future__ import annotations

import argparse
import itertools
import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from gcs.evaluation.report import SimParams
from gcs.options import add_scene_options, add_sim_options, formation_and_start, sim_params
from gcs.planning.formations import Formation
from gcs.planning.modes import Mode
from protocol.errors import InputError

# Not variable: the trials draw their own starts and noise from (seed, trial); a center's value
# X,Y would need another list separator, and a leader index is the operator's, not the scene's.
FIXED = frozenset({"seed", "positions", "center", "leader"})
BOOLEANS = {"yes": True, "true": True, "on": True, "no": False, "false": False, "off": False}
EXAMPLE = "e.g. sigma=0.5,1,2 or sigma=0.5:4:8"
MAX_COUNT = 10_000


@dataclass(frozen=True)
class Setting:
    """What a trial flies: the formation, the number of vehicles, the mode and the SimParams."""

    formation: Formation
    vehicles: int
    mode: Mode
    params: SimParams


@dataclass(frozen=True)
class Axis:
    """One option (named as on the command line, without the dashes) and its values."""

    name: str
    values: tuple

    @property
    def numeric(self) -> bool:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)


@dataclass(frozen=True)
class Point:
    """One grid point: a value per axis, and its Setting."""

    values: tuple
    setting: Setting

    def label(self, axes: tuple[Axis, ...]) -> str:
        return ", ".join(f"{a.name}={v}" for a, v in zip(axes, self.values, strict=True))


@dataclass(frozen=True)
class Grid:
    """The axes and every combination of their values (the last axis varies fastest)."""

    axes: tuple[Axis, ...]
    points: tuple[Point, ...]

    @property
    def varied(self) -> tuple[Axis, ...]:
        """The axes with more than one value (an axis of one value fixes an option)."""
        return tuple(a for a in self.axes if len(a.values) > 1)


@cache
def _scene_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(add_help=False)
    add_scene_options(parser)
    add_sim_options(parser)
    return parser


def options() -> dict[str, argparse.Action]:
    """The options a sweep can vary, by name."""
    return {
        action.option_strings[0].removeprefix("--"): action
        for action in _scene_parser()._actions
        if action.option_strings and action.dest not in FIXED
    }


def _value(name: str, option: argparse.Action, text: str):
    """One value, as the option's own parser would take it."""
    where = f"--vary {name}: {text!r}"
    if option.nargs == 0:  # a flag such as --latch
        if text.lower() not in BOOLEANS:
            raise InputError(f"{where} is not one of {', '.join(BOOLEANS)}")
        return BOOLEANS[text.lower()]
    convert = option.type or str
    try:
        value = convert(text)
    except (ValueError, TypeError, argparse.ArgumentTypeError):
        raise InputError(f"{where} is not a valid {convert.__name__}") from None
    if option.choices is not None and value not in option.choices:
        raise InputError(f"{where} is not one of {', '.join(map(str, option.choices))}")
    return value


def _range(name: str, option: argparse.Action, text: str) -> list[str]:
    """FIRST:LAST:COUNT as the texts of its COUNT values."""
    where = f"--vary {name}={text}"
    if option.type not in (int, float):
        raise InputError(f"{where}: {name} takes a list of values, not a range")
    parts = text.split(":")
    try:
        first, last, count = float(parts[0]), float(parts[1]), int(parts[2])
    except (ValueError, IndexError):
        raise InputError(f"{where}: a range is FIRST:LAST:COUNT, {EXAMPLE}") from None
    if len(parts) != 3 or not (math.isfinite(first) and math.isfinite(last)):
        raise InputError(f"{where}: a range is FIRST:LAST:COUNT, {EXAMPLE}")
    if not 2 <= count <= MAX_COUNT:
        raise InputError(f"{where}: COUNT must be from 2 to {MAX_COUNT}, got {count}")
    values = np.linspace(first, last, count)
    if option.type is float:
        return [f"{v:.12g}" for v in values]
    whole = np.round(values)
    if not np.allclose(values, whole, rtol=0, atol=1e-9):
        raise InputError(f"{where}: {name} takes whole numbers, and the range gives {values}")
    return [str(int(v)) for v in whole]


def parse_axis(text: str) -> Axis:
    """`NAME=VALUES`, or an InputError naming what is wrong with it."""
    name, equals, values = text.partition("=")
    name = name.strip().replace("_", "-")
    if not equals:
        raise InputError(f"--vary {text!r}: expected NAME=VALUES, {EXAMPLE}")
    known = options()
    if name not in known:
        raise InputError(f"--vary: unknown name {name!r}; known: {', '.join(known)}")
    if not values.strip():
        raise InputError(f"--vary {name}=: no values, {EXAMPLE}")
    option = known[name]
    texts = _range(name, option, values) if ":" in values else values.split(",")
    if not all(t.strip() for t in texts):
        raise InputError(f"--vary {name}={values}: an empty value in the list")
    parsed = tuple(_value(name, option, t.strip()) for t in texts)
    if len(set(parsed)) < len(parsed):
        raise InputError(f"--vary {name}={values}: a value appears twice")
    return Axis(name, parsed)


def resolve(axes: tuple[Axis, ...], values: tuple) -> Setting:
    """The Setting of one point: the simulator's defaults with the point's values."""
    args = _scene_parser().parse_args([])
    known = options()
    for axis, value in zip(axes, values, strict=True):
        setattr(args, known[axis.name].dest, value)
    formation, start = formation_and_start(args)
    return Setting(formation, len(start), Mode(args.mode), sim_params(args))


def grid_of(varies: list[str], fixed: dict[str, object] | None = None) -> Grid:
    """The grid of the `--vary` options given, each of `fixed` an axis of one value (options the
    command takes by themselves, like --formation), or an InputError naming the first problem.
    """
    if not varies:
        raise InputError(f"a sweep needs at least one --vary NAME=VALUES, {EXAMPLE}")
    axes = tuple(parse_axis(text) for text in varies)
    axes += tuple(Axis(name, (value,)) for name, value in (fixed or {}).items())
    names = [a.name for a in axes]
    for name in names:
        if names.count(name) > 1:
            raise InputError(f"{name} is given more than once")
    points = []
    for values in itertools.product(*(a.values for a in axes)):
        try:
            setting = resolve(axes, values)
        except InputError as exc:
            raise InputError(f"sweep point {Point(values, None).label(axes)}: {exc}") from None
        points.append(Point(values, setting))
    return Grid(axes, tuple(points))
