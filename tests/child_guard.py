"""A pytest plugin that keeps the in-process tests in process: a test that starts a child process
(subprocess, os.fork, os.exec*, os.posix_spawn, os.system, a multiprocessing or Dask worker) in
its setup, call or teardown and is not marked `process` fails, naming what it started.

Children are seen by an audit hook (`sys.addaudithook`, which cannot be removed: it is added
once per interpreter) and, for multiprocessing's spawn and forkserver starts, which raise no
audit event, by a wrapper around the function they start their processes with."""

from __future__ import annotations

import multiprocessing.util
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import pytest

CHILD_EVENTS = {"subprocess.Popen", "os.exec", "os.fork", "os.forkpty", "os.posix_spawn"}
CHILD_EVENTS |= {"os.spawn", "os.system"}
"""The audit events of starting another program or a copy of this process."""

_watching: list[list[str]] = []
"""What each test phase under way has started, innermost last (a test may run pytest)."""
_installed = False


def _started(what: str) -> None:
    for started in _watching:
        started.append(what if len(what) <= 120 else what[:117] + "...")


def _audit(event: str, args: tuple) -> None:
    if event in CHILD_EVENTS and _watching:
        command = args[1] if event in {"subprocess.Popen", "os.exec", "os.posix_spawn"} else args
        _started(" ".join([event, *map(_text, command)]))


def _text(part: object) -> str:
    return os.fsdecode(part) if isinstance(part, (str, bytes, os.PathLike)) else str(part)


def _watched(spawnv_passfds):
    def spawn(path, args, passfds):
        _started(" ".join(["multiprocessing", *map(_text, args)]))
        return spawnv_passfds(path, args, passfds)

    return spawn


def pytest_configure(config: pytest.Config) -> None:
    global _installed
    if not _installed:
        sys.addaudithook(_audit)
        multiprocessing.util.spawnv_passfds = _watched(multiprocessing.util.spawnv_passfds)
        _installed = True


@contextmanager
def _watch(item: pytest.Item) -> Iterator[None]:
    started: list[str] = []
    _watching.append(started)
    try:
        yield
    finally:
        _watching.pop()
    if started and item.get_closest_marker("process") is None:
        pytest.fail(
            f"{item.nodeid} started a child process but is not marked `process` "
            f"(@pytest.mark.process, or pytestmark in its module); it started:\n  "
            + "\n  ".join(started),
            pytrace=False,
        )


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Iterator[None]:
    with _watch(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Iterator[None]:
    with _watch(item):
        return (yield)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item: pytest.Item) -> Iterator[None]:
    with _watch(item):
        return (yield)
