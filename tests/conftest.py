"""Fixtures shared by the tests. Tests that start child processes are marked `process` (a test
that starts one unmarked fails: child_guard): `pytest -m "not process"` runs the in-process
tests alone."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator

import child_guard
import pytest
from harness import CLI, Child

from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID
from vehicle_sim.process import open_link, serve, vehicle_of


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(child_guard, "child_guard")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under pytest-xdist (`--dist loadgroup`), the tests that fly the ground station and
    vehicles as processes (those that use `spawn`, and those marked `flies`) run one at a time,
    all on one worker: they fly in real time, and two at once would share the cores. Every
    other test goes with its module (module-scoped fixtures are made once), unless it names its
    own group (children that fly nothing, such as Dask's, run beside the flights)."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        if item.get_closest_marker("xdist_group"):
            continue
        flies = "spawn" in getattr(item, "fixturenames", ()) or item.get_closest_marker("flies")
        item.add_marker(pytest.mark.xdist_group("flies" if flies else item.path.name))


@pytest.fixture(name="spawn")
def spawn_fixture(tmp_path) -> Iterator[Callable[..., Child]]:
    """Start `formation` children (spawn(*args)) or other tools (spawn(command=[...])), by
    default in the test's temporary directory (so recordings land in its logs/); every one is
    killed when the test ends."""
    children: list[Child] = []

    def start(*args: str, command: list[str] | None = None, cwd: str | None = None) -> Child:
        command = CLI + [str(a) for a in args] if command is None else command
        child = Child(command, cwd or str(tmp_path))
        children.append(child)
        return child

    yield start
    for child in children:
        child.kill()


@pytest.fixture(name="hub")
def hub_fixture() -> Iterator[Link]:
    """A ground-station Link on an ephemeral loopback port, played by the test."""
    with Link("udpin:127.0.0.1:0", source_system=GCS_SYSID, source_component=GCS_COMPID) as link:
        yield link


@pytest.fixture(name="fleet")
def fleet_fixture() -> Iterator:
    """fleet(configs, port) serves Vehicles (PlainVehicles for PlainConfigs) on their own
    threads, each on its own loopback Link to the station's port, while `running` is set (by
    default: until the test ends)."""
    everyone = threading.Event()
    everyone.set()
    threads, links = [], []

    def start(configs, port: int, running: threading.Event = everyone) -> list:
        vehicles = [vehicle_of(c, time.monotonic()) for c in configs]
        for vehicle in vehicles:
            link = open_link(vehicle.config, f"udpout:127.0.0.1:{port}")
            thread = threading.Thread(
                target=serve, args=(vehicle, link, lambda: running.is_set() and everyone.is_set())
            )
            thread.start()
            threads.append(thread)
            links.append(link)
        return vehicles

    yield start
    everyone.clear()
    for thread in threads:
        thread.join(timeout=5)
    for link in links:
        link.close()
