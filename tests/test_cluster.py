"""`formation experiment --cluster`: trials on a real Dask scheduler and workers (`dask
scheduler`, `dask worker` child processes on 127.0.0.1, ephemeral ports), against the same
experiments run locally; a worker killed mid-run; a trial the cluster gives up, a scheduler
lost mid-run, and one that is not there."""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from distributed import Client, get_task_stream
from harness import Child, free_port

from gcs.cli import main

pytestmark = [pytest.mark.process, pytest.mark.xdist_group("cluster")]

DASK = [sys.executable, "-m", "dask"]
LOOPBACK = ["--host", "127.0.0.1", "--dashboard-address", "127.0.0.1:0"]
QUICK = ["experiment", "cost-comparison", "--quick"]
SWEEP = ["experiment", "sweep", "--vary", "sigma=0.5:2:3", "--vary", "vehicles=6,9"]
SWEEP += ["--trials", "2"]
# A progress line, as printed once per tenth of a batch when stderr is not a terminal.
PROGRESS = re.compile(r"\S.* {2}\[#* *\] {2}\d+/\d+ +\d+% {2}\d+ s, about (\d+|nan) s left")


class Cluster:
    """A `dask scheduler` and its `dask worker`s (no nanny, so that killing one kills the worker;
    one thread each), and a client of the test's own to watch them."""

    def __init__(self, directory: Path, workers: int) -> None:
        self.directory = directory
        self.children: list[Child] = []
        scheduler = self.start([*DASK, "scheduler", *LOOPBACK, "--port", "0"])
        line = scheduler.stderr.wait(lambda s: "Scheduler at:" in s)
        self.address = re.search(r"tcp://127\.0\.0\.1:\d+", line).group()
        for k in range(workers):
            self.worker(f"w{k}")
        self.client = Client(self.address, set_as_default=False)

    def start(self, command: list[str]) -> Child:
        self.children.append(Child(command))
        return self.children[-1]

    def worker(self, name: str) -> Child:
        """A new worker, once the scheduler has it."""
        command = [*DASK, "worker", self.address, *LOOPBACK, "--nthreads", "1", "--no-nanny"]
        child = self.start([*command, "--name", name, "--local-directory", str(self.directory)])
        child.stderr.wait(lambda line: "Registered to:" in line)
        return child

    def address_of(self, name: str) -> str:
        (address,) = [
            a for a, w in self.client.scheduler_info()["workers"].items() if w["name"] == name
        ]
        return address

    def when_busy(self, run: Child, worker: str | None = None) -> None:
        """Wait until the worker (any, if None) is running or holds a trial of `run`."""
        deadline = time.monotonic() + 60
        address = None if worker is None else self.address_of(worker)
        workers = None if address is None else [address]
        while not any(self.client.processing(workers=workers).values()):
            assert time.monotonic() < deadline and run.process.poll() is None, "never busy"
            time.sleep(0.01)

    def close(self) -> None:
        self.client.close()
        for child in self.children:
            child.kill()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[Cluster]:
    cluster = Cluster(tmp_path_factory.mktemp("dask"), workers=2)
    yield cluster
    cluster.close()


@pytest.fixture(scope="module")
def local(tmp_path_factory) -> dict[str, Path]:
    """The quick cost comparison and a small sweep, run in this process."""
    out = {"quick": tmp_path_factory.mktemp("quick"), "sweep": tmp_path_factory.mktemp("sweep")}
    assert main([*QUICK, "--workers", "1", "--out", str(out["quick"])]) == 0
    assert main([*SWEEP, "--workers", "1", "--out", str(out["sweep"])]) == 0
    return out


def files(directory: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(directory.iterdir())}


def trial_rows(path: Path, last: int) -> list[str]:
    """The lines of a cost-comparison trials.csv up to trial `last`, with the header."""
    header, *rows = path.read_text().splitlines()
    return [header] + [row for row in rows if int(row.split(",")[0]) <= last]


@pytest.mark.parametrize(("argv", "name"), [(QUICK, "quick"), (SWEEP, "sweep")])
def test_the_cluster_writes_the_files_of_a_local_run_byte_for_byte(
    cluster, local, spawn, tmp_path, argv, name
):
    out = tmp_path / "cluster"
    with get_task_stream(cluster.client) as stream:
        run = spawn(*argv, "--cluster", cluster.address, "--out", out)
        assert run.wait() == 0, "\n".join(run.stderr.lines)
    assert files(out) == files(local[name])
    trials = 8 if name == "quick" else 12
    ran = [task for task in stream.data if task["key"].startswith("trial-")]
    assert len(ran) == trials, ran
    assert {task["worker"] for task in ran} <= set(cluster.client.scheduler_info()["workers"])
    label = "cost-comparison" if name == "quick" else "sweep"
    assert any(
        re.match(rf"{label}  \[#+ *\]  {trials}/{trials}  100%", s) for s in run.stderr.lines
    )


def test_the_trials_of_a_worker_killed_mid_run_are_run_again_elsewhere(
    cluster, local, spawn, tmp_path
):
    victim = cluster.worker("victim")
    address = cluster.address_of("victim")
    out = tmp_path / "cluster"
    run = spawn(*QUICK, "--trials", "12", "--cluster", cluster.address, "--out", out)
    cluster.when_busy(run, "victim")
    victim.process.kill()
    assert run.wait() == 0, "\n".join(run.stderr.lines)
    (removed,) = [
        event
        for _, event in cluster.client.get_events("all")
        if event.get("action") == "remove-worker" and event.get("worker") == address
    ]
    assert not removed["expected"]
    # The scheduler's own record: the victim held trials when it died, yet all 12 came back.
    assert any(key.startswith("trial-") for key in removed["processing-tasks"]), removed
    assert trial_rows(out / "trials.csv", 7) == trial_rows(local["quick"] / "trials.csv", 7)
    rows = (out / "trials.csv").read_text().splitlines()[1:]
    assert sorted({int(row.split(",")[0]) for row in rows}) == list(range(12))


def error_after_progress(lines: list[str]) -> str:
    """The one error line a failed run ends with; trials finished before the failure may have
    printed progress lines first, and nothing else may come (no traceback, no log)."""
    *progress, error = lines
    assert all(PROGRESS.fullmatch(line) for line in progress), lines
    return error


def test_a_trial_given_up_and_a_lost_scheduler_are_one_line_and_exit_2(
    monkeypatch, spawn, tmp_path
):
    """With allowed-failures 0 the scheduler gives a trial up (KilledWorker) as soon as one
    worker dies running it; then the scheduler itself is killed mid-run."""
    monkeypatch.setenv("DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES", "0")
    cluster = Cluster(tmp_path, workers=1)
    try:
        run = spawn(*QUICK, "--cluster", cluster.address, "--out", tmp_path / "a")
        cluster.when_busy(run)
        cluster.children[1].process.kill()
        assert run.wait() == 2
        line = error_after_progress(run.stderr.lines)
        assert line.startswith(
            f"formation experiment: error: the Dask cluster at {cluster.address} gave a trial up: "
        ), line
        cluster.worker("w1")
        run = spawn(*QUICK, "--cluster", cluster.address, "--out", tmp_path / "b")
        cluster.when_busy(run)
        cluster.children[0].process.kill()
        assert run.wait() == 2
        assert error_after_progress(run.stderr.lines) == (
            f"formation experiment: error: the Dask cluster at {cluster.address} dropped the trials"
        )
    finally:
        cluster.close()


def test_an_unreachable_scheduler_is_one_line_and_exit_2(spawn, tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    run = spawn(*QUICK, "--cluster", address, "--out", tmp_path / "out")
    assert run.wait(timeout=30) == 2
    assert run.stderr.lines == [
        f"formation experiment: error: --cluster: no Dask scheduler answered at {address} "
        "within 5 s"
    ]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("foo://x", "unknown address scheme 'foo'"),
        ("127.0.0.1", "missing port number"),
    ],
)
def test_a_malformed_address_is_one_line_and_exit_2(address, message, capsys, tmp_path):
    assert main([*QUICK, "--cluster", address, "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert f"is not a scheduler address: {message}" in error and error.count("\n") == 1
