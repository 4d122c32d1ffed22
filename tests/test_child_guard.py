"""The guard itself (child_guard): in a pytest run of its own, a test that starts a child process
fails unless it is marked `process`, whichever way it starts it and in whichever phase."""

from __future__ import annotations

import pytest

TESTS = """
import multiprocessing
import os
import subprocess

import pytest


@pytest.fixture
def child():
    subprocess.run(["true"], check=True)


def test_in_process():
    assert os.getpid()


def test_popen():
    subprocess.run(["true"], check=True)


def test_fork():
    if os.fork() == 0:
        os._exit(0)
    os.wait()


def test_multiprocessing_spawn():
    process = multiprocessing.get_context("spawn").Process(target=os.getpid)
    process.start()
    process.join()


def test_in_a_fixture(child):
    pass


@pytest.mark.process
def test_marked(child):
    subprocess.run(["true"], check=True)
"""


@pytest.mark.process  # its run's tests start children
def test_an_unmarked_test_that_starts_a_child_fails_naming_it(pytester):
    pytester.makeini("[pytest]\nmarkers = process: starts child processes\n")
    pytester.makepyfile(test_children=TESTS)
    result = pytester.runpytest("-p", "child_guard", "-p", "no:cacheprovider", "-rfE")
    result.assert_outcomes(passed=2, failed=3, errors=1)
    for name, what in [
        ("test_popen", "subprocess.Popen true"),
        ("test_fork", "os.fork"),
        ("test_multiprocessing_spawn", "multiprocessing "),
        ("test_in_a_fixture", "subprocess.Popen true"),
    ]:
        header = f"test_children.py::{name} started a child process but is not marked `process`*"
        result.stdout.fnmatch_lines([header, f"  {what}*"], consecutive=True)
