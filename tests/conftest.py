"""Fixtures shared by the tests. Tests that start child processes are marked `process`:
`pytest -m "not process"` runs the in-process tests alone."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from harness import CLI, Child

from protocol.link import Link
from protocol.mavlink import GCS_COMPID, GCS_SYSID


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
