"""What the process tests share: `formation` child processes whose output lines are collected
as they come, free loopback ports, and waiting on conditions with timeouts (never fixed sleeps).
The fixtures built on them are in conftest.py."""

from __future__ import annotations

import contextlib
import io
import json
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import TypeVar

from gcs.cli import main
from gcs.station.observer import EventKind, NullObserver
from protocol.link import Link, Received
from protocol.mavlink import MAVLinkMessage, dialect

CLI = [sys.executable, "-m", "gcs.cli"]
TIMEOUT_S = 60.0
LOW_ALTITUDE_M = 1.0
"""Tests whose point is not the climb fly this low: our vehicles' take-off takes a third of a
second, their landing a second."""
"""Generous: starting Python processes on two loaded cores is slow."""

T = TypeVar("T")


def formation(*args: object) -> subprocess.CompletedProcess:
    """`formation ARGS` in this process (the same main, without a child's start-up time): its
    status, standard output and standard error."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main([str(a) for a in args])
        except SystemExit as exit_:  # argparse's errors
            status = exit_.code
    return subprocess.CompletedProcess(list(args), status, out.getvalue(), err.getvalue())


def free_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (for tools that cannot take port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Lines:
    """The lines of one stream of a child, read by a thread as they arrive."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._closed = False
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._changed:
                self.lines.append(line.rstrip("\n"))
                self._changed.notify_all()
        with self._changed:
            self._closed = True
            self._changed.notify_all()

    def wait(self, match: Callable[[str], bool], timeout: float = TIMEOUT_S, nth: int = 1) -> str:
        """The nth line for which match holds, waiting up to timeout for it."""
        deadline = time.monotonic() + timeout
        seen = found = 0
        with self._changed:
            while True:
                for line in self.lines[seen:]:
                    found += match(line)
                    if found == nth:
                        return line
                seen = len(self.lines)
                left = deadline - time.monotonic()
                if self._closed or left <= 0:
                    raise AssertionError("no such line; got:\n" + "\n".join(self.lines[-30:]))
                self._changed.wait(left)

    def closed(self, timeout: float = TIMEOUT_S) -> list[str]:
        """Every line, once the stream has ended."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError("stream still open")
                self._changed.wait(left)
            return list(self.lines)


class Child:
    """A child process (`formation ...` unless another command is given)."""

    def __init__(self, command: list[str], cwd: str | None = None) -> None:
        self.process = subprocess.Popen(
            command,
            cwd=cwd,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.stdout = Lines(self.process.stdout)
        self.stderr = Lines(self.process.stderr)

    @property
    def pid(self) -> int:
        return self.process.pid

    def event(self, kind: str, timeout: float = TIMEOUT_S, nth: int = 1, **fields) -> dict:
        """The nth JSON event line on stderr of this kind with these field values."""

        def match(line: str) -> bool:
            if not line.startswith("{"):
                return False
            event = json.loads(line)
            return event.get("event") == kind and all(event.get(k) == v for k, v in fields.items())

        return json.loads(self.stderr.wait(match, timeout, nth))

    def wait(self, timeout: float = TIMEOUT_S) -> int:
        """Its exit status, once it has exited (and its output is all read)."""
        status = self.process.wait(timeout)
        self.stdout.closed()
        self.stderr.closed()
        return status

    def stop(self, timeout: float = TIMEOUT_S) -> int:
        """SIGTERM, then wait for it to exit."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
        return self.wait(timeout)

    def report(self) -> dict:
        """Stop a vehicle and read the JSON line it prints when stopped."""
        assert self.stop() == 0, "\n".join(self.stderr.lines)
        return json.loads(self.stdout.lines[-1])

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()


def gcs_port(gcs: Child) -> int:
    """The port a `formation gcs --listen udpin:127.0.0.1:0` child announced."""
    line = gcs.stderr.wait(lambda s: "listening on" in s)
    return int(line.rsplit(":", 1)[1])


class Events(NullObserver):
    """An in-process station's observer that keeps every event (read from any thread)."""

    def __init__(self) -> None:
        self.events: list[tuple[float, EventKind, dict]] = []
        self._lock = threading.Lock()

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        with self._lock:
            self.events.append((time_s, kind, data))

    def of(self, kind: EventKind) -> list[dict]:
        with self._lock:
            return [data for _, k, data in self.events if k == kind]


def vehicle_args(sysid: int, port: int, *extra: str) -> list[str]:
    return ["vehicle", f"--sysid={sysid}", f"--connect=udpout:127.0.0.1:{port}", *extra]


def until(value: Callable[[], T | None], timeout: float = TIMEOUT_S, every: float = 0.05) -> T:
    """value() once it is not None (polled every `every` s); AssertionError on timeout."""
    deadline = time.monotonic() + timeout
    while (got := value()) is None:
        assert time.monotonic() < deadline, f"timed out waiting for {value.__name__}"
        time.sleep(every)
    return got


def receive(link: Link, done: Callable[[list[Received]], bool], timeout: float = TIMEOUT_S):
    """Poll the link until done(everything received so far) holds; AssertionError on timeout."""
    got: list[Received] = []
    deadline = time.monotonic() + timeout
    while not done(got):
        if time.monotonic() > deadline:
            kinds = sorted({r.msg.get_type() for r in got})
            raise AssertionError(f"timed out; received {len(got)} frames of {kinds}")
        got += link.poll(0.05)
    return got


def of_type(got: list[Received], kind: str) -> list:
    return [r.msg for r in got if r.msg.get_type() == kind]


def from_system(msg: MAVLinkMessage, sysid: int, compid: int = 1, seq: int = 0) -> MAVLinkMessage:
    """msg as it arrives from system sysid: packed with that header, then parsed back."""
    sender = dialect.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    sender.seq = seq
    return dialect.MAVLink(None).parse_char(msg.pack(sender))
