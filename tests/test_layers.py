"""The layers import one way: `protocol/` imports nothing of ours, `vehicle_sim/` only
`protocol/`, `gcs/` both; and a vehicle process loads only what a vehicle needs."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest
from harness import receive, vehicle_args

ROOT = Path(__file__).parents[1]
OURS = ("protocol", "vehicle_sim", "gcs")
MAY_IMPORT = {
    "protocol": {"protocol"},
    "vehicle_sim": {"protocol", "vehicle_sim"},
    "gcs": {"protocol", "vehicle_sim", "gcs"},
}
NOT_FOR_A_VEHICLE = {"scipy", "matplotlib", "mcap"}
"""The ground station's planner, plots and recorder: a vehicle needs none of them."""


def imports(path: Path) -> set[str]:
    """The top-level packages a module imports anywhere (also inside functions)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            names.add(path.relative_to(ROOT).parts[0])
    return names


def modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", OURS)
def test_each_layer_imports_only_the_layers_below_it(package):
    wrong = {
        str(path.relative_to(ROOT)): sorted((imports(path) & set(OURS)) - MAY_IMPORT[package])
        for path in modules(package)
    }
    assert {path: names for path, names in wrong.items() if names} == {}


def test_no_vehicle_module_imports_the_ground_stations_libraries():
    heavy = {
        str(path.relative_to(ROOT)): sorted(imports(path) & NOT_FOR_A_VEHICLE)
        for path in modules("vehicle_sim") + modules("protocol")
    }
    assert {path: names for path, names in heavy.items() if names} == {}


def submodules(path: Path) -> set[str]:
    """The modules of ours a module imports, dotted (`gcs.station.loop`)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module)
    return {name for name in names if name.split(".")[0] in OURS}


def test_the_planning_core_imports_neither_the_station_nor_the_commands():
    wrong = {
        str(path.relative_to(ROOT)): sorted(
            name
            for name in submodules(path)
            if name.startswith(("gcs.station", "gcs.commands", "gcs.cli", "gcs.launcher"))
        )
        for path in modules("gcs/planning")
    }
    assert {path: names for path, names in wrong.items() if names} == {}


def test_the_experiments_import_no_command():
    """Their configuration is `gcs.options`', not a command's argparse."""
    wrong = {
        str(path.relative_to(ROOT)): sorted(
            name for name in submodules(path) if name.startswith(("gcs.commands", "gcs.cli"))
        )
        for path in modules("gcs/experiments")
    }
    assert {path: names for path, names in wrong.items() if names} == {}


def test_the_rule_is_checked_on_real_imports():
    assert imports(ROOT / "gcs" / "station" / "loop.py") >= {"gcs", "protocol"}
    assert "protocol" in imports(ROOT / "vehicle_sim" / "vehicle.py")


@pytest.mark.process
def test_a_vehicle_process_loads_nothing_of_the_ground_station(spawn, hub):
    command = [sys.executable, "-X", "importtime", "-m", "gcs.cli", *vehicle_args(1, hub.port)]
    vehicle = spawn(command=command)
    receive(hub, lambda got: any(r.msg.get_type() == "LOCAL_POSITION_NED" for r in got))
    assert vehicle.stop() == 0
    loaded = {
        line.split("|")[-1].strip()
        for line in vehicle.stderr.lines
        if line.startswith("import time:") and "|" in line
    }
    assert "vehicle_sim.vehicle" in loaded and "protocol.link" in loaded
    assert {name.split(".")[0] for name in loaded} & NOT_FOR_A_VEHICLE == set()
    # `gcs` itself is the package of the `formation` entry point (gcs.cli runs as __main__).
    assert sorted(name for name in loaded if name.startswith("gcs")) == ["gcs"]
