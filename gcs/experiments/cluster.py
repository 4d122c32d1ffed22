"""Trials on a Dask cluster: a `concurrent.futures` executor whose tasks a Dask scheduler places
on its workers (docs/reproduction.md#on-a-dask-cluster).

A worker lost mid-run is Dask's to handle: the scheduler sends the tasks it held to another
worker, and gives a task up (KilledWorker) only once `distributed.scheduler.allowed-failures`
workers (3 by default) have died running it. Dask is an optional extra, imported only here and
only when a cluster is asked for.
"""

from __future__ import annotations

import asyncio
import logging
from concurrent.futures import Executor, Future

from protocol.errors import InputError

CONNECT_TIMEOUT_S = 5.0


def _dask():
    try:
        import distributed
    except ImportError:
        raise InputError("--cluster needs Dask: pip install 'formation-gcs[cluster]'") from None
    return distributed


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
    """An InputError unless a Dask scheduler answers at `address` within `timeout` seconds.

    Asked before a Client is made: a Client that fails to connect still tries to close its
    connection when it is collected, which takes seconds and prints a traceback.
    """
    comm = _dask().comm

    async def probe() -> None:
        connection = await comm.connect(address, timeout=timeout)
        await connection.close()

    try:
        asyncio.run(probe())
    except ValueError as exc:
        raise InputError(f"--cluster {address!r} is not a scheduler address: {exc}") from None
    except OSError:
        raise InputError(
            f"--cluster: no Dask scheduler answered at {address} within {timeout:g} s"
        ) from None


class ClusterExecutor(Executor):
    """Submits to the Dask scheduler at `address` (e.g. tcp://10.0.0.5:8786). A task the cluster
    dropped (its scheduler gone) or gave up (KilledWorker) fails with an InputError that says
    so; a task's own exception is passed on as it is."""

    def __init__(self, address: str, timeout: float = CONNECT_TIMEOUT_S) -> None:
        check_reachable(address, timeout)
        # When the scheduler goes, the client logs each failed reconnection with a traceback;
        # what that means for the trials reaches us through their futures (_settle).
        logging.getLogger("distributed.client").setLevel(logging.CRITICAL)
        self.address = address
        self._client = _dask().Client(address, timeout=timeout, set_as_default=False)
        # pure=False: every submission is a task of its own, never merged with an equal one.
        self._executor = self._client.get_executor(pure=False)

    def submit(self, fn, /, *args, **kwargs) -> Future:
        outcome: Future = Future()
        self._executor.submit(fn, *args, **kwargs).add_done_callback(
            lambda done: self._settle(outcome, done)
        )
        return outcome

    def _settle(self, outcome: Future, done: Future) -> None:
        if done.cancelled():
            outcome.set_exception(
                InputError(f"the Dask cluster at {self.address} dropped the trials")
            )
        elif isinstance(done.exception(), _dask().KilledWorker):
            outcome.set_exception(
                InputError(
                    f"the Dask cluster at {self.address} gave a trial up: {done.exception()}"
                )
            )
        elif done.exception() is not None:
            outcome.set_exception(done.exception())
        else:
            outcome.set_result(done.result())

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._executor.shutdown(wait=wait and not cancel_futures)
        self._client.close()
