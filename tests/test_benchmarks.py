"""Every benchmark script runs at --quick settings, as a child process, and prints its table (not
its numbers)."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
TIMEOUT_S = 120.0
"""Generous: the scripts start Python processes on two loaded cores."""

pytestmark = pytest.mark.process

COLUMNS = {
    "assignment": ["n", "leader ours (s)", "leader paper (s)", "center (s)"],
    "bounds": ["function", "per point (ms)", "x theorem1"],
    "density": ["n", "case", "phase", "reached", "slots by seed", "collisions"],
    "faults": ["fault", "n", "reached", "collisions", "min sep (m)", "detect (s)", "re-plan (s)"],
    "leader_tree": ["n", "case", "tree depth", "reached", "slots by seed", "collisions"],
    "link": ["vehicles", "rx frames/s", "lost (seq gaps)", "reached", "RSS max MB"],
    "command_latency": ["vehicles", "command", "reply s", "acted s (slowest)", "acted", "goal s"],
    "recording": ["measure", "value"],
    "safety": ["case", "collisions", "min separation", "reached"],
    "scale": ["vehicles", "phases reached", "lost (seq gaps)", "kernel UDP drops", "peak total MB"],
    "simulator": ["vehicles", "slots/s"],
    "state_loss": ["loss", "collisions", "min separation", "mean slots"],
}
"""Columns each table must have (not all it has)."""


def table(output: str) -> tuple[list[str], list[str]]:
    """The columns of the first table printed (the line above a rule of dashes) and its rows."""
    lines = output.splitlines()
    rule = next(i for i, line in enumerate(lines) if i > 0 and re.fullmatch(r"-+( +-+)*", line))
    width = len(lines[rule])  # every row is padded to the rule's width
    rows = list(itertools.takewhile(lambda line: len(line) == width, lines[rule + 1 :]))
    return re.split(r"\s{2,}", lines[rule - 1].strip()), rows


@pytest.mark.parametrize(
    "name",
    [
        "assignment",
        "bounds",
        "density",
        pytest.param("faults", marks=pytest.mark.flies),
        "leader_tree",
        pytest.param("link", marks=pytest.mark.flies),
        pytest.param("command_latency", marks=pytest.mark.flies),
        "recording",
        "safety",
        pytest.param("scale", marks=pytest.mark.flies),
        "simulator",
        "state_loss",
    ],
)
def test_benchmark_runs_quick(name):
    """`python benchmarks/NAME.py --quick` from the repository root: exit 0, the table's columns
    and at least one row."""
    done = subprocess.run(
        [sys.executable, f"benchmarks/{name}.py", "--quick"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr
    columns, rows = table(done.stdout)
    assert set(COLUMNS[name]) <= set(columns), columns
    assert rows, done.stdout
