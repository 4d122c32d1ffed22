"""Recorder: the GCS's observer. It records every frame, event and scene to one MCAP file.

The GCS's side costs little per frame: the frame's bytes, time, direction and peer are appended
to a buffer that goes, every FLUSH_S or FLUSH_BYTES, down a pipe to a writer process
(gcs/recording/writer.py), which decodes and writes the file on another core.
"""

from __future__ import annotations

import atexit
import contextlib
import fcntl
import json
import logging
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from datetime import datetime
from pathlib import Path

from gcs.recording.metadata import jsonable, run_metadata
from gcs.recording.wire import (
    EVENT,
    FRAME,
    PIPE_HEADER,
    SCENE,
    START,
    encode_peer,
    frame_flags,
)
from protocol.address import SockAddr
from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, Origin
from protocol.mavlink import MAVLinkMessage
from vehicle_sim.fence import Fence

logger = logging.getLogger(__name__)

FLUSH_S = 0.05
FLUSH_BYTES = 64 * 1024
PIPE_BYTES = 1 << 20
"""Pipe capacity asked for, to absorb bursts while the writer catches up (Linux)."""
CLOSE_TIMEOUT_S = 30.0

_FRAME_HEAD = struct.Struct(PIPE_HEADER.format + "BHB")
"""A frame's pipe header, then the start of its entry after the time: flags, frame length,
address length."""


def log_path(directory: str | Path = "logs", now: datetime | None = None) -> Path:
    """Where a run's recording goes by default: logs/formation-YYYYmmdd-HHMMSS-mmm.mcap."""
    now = now or datetime.now()
    return Path(directory) / f"formation-{now:%Y%m%d-%H%M%S}-{now.microsecond // 1000:03d}.mcap"


class Recorder:
    """Records a GCS run to path (parents created). Pass ``frame`` as the Link's on_frame; call
    ``event`` and ``scene`` as things happen, ``close`` at the end. origin: the station's, around
    which the scenes' positions are given latitudes and longitudes; fence: the station's, drawn in
    every scene and on the map. Its calls may come from
    several threads (a station's beacon sends, and so records, frames while its loop records
    events).

    ``close`` may be called from a signal handler (``finish_on_signals`` installs such
    handlers): if the signal interrupted one of the recorder's own calls, the file is finished
    as that call returns. After close, every call is ignored. The file is also finished if the
    process exits without calling close, and if it is killed (the writer process then finishes
    it; only the last FLUSH_S of frames are lost)."""

    def __init__(
        self,
        path: str | Path,
        *,
        command_line: Sequence[str] | None = None,
        parameters: Mapping[str, object] | None = None,
        seed: int | None = None,
        link: str = "",
        origin: Origin = DEFAULT_ORIGIN,
        fence: Fence | None = None,
    ) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            output = open(self.path, "wb")  # noqa: SIM115 (handed to the writer process)
        except OSError as exc:
            raise InputError(f"cannot write recording {self.path}: {exc.strerror}") from None
        with output:
            self._writer = subprocess.Popen(
                [sys.executable, "-m", "gcs.recording.writer", str(output.fileno())],
                stdin=subprocess.PIPE,
                pass_fds=(output.fileno(),),
                process_group=0,  # a Ctrl-C or a kill of the GCS's group must not stop it
            )
        assert self._writer.stdin is not None
        self._pipe = self._writer.stdin.fileno()
        _grow_pipe(self._pipe)
        self._buffer = bytearray()
        self._peers: dict[SockAddr, tuple[int, bytes]] = {}
        self._flushed = time.monotonic()
        self._lock = threading.RLock()
        self._appending = 0
        self._close_pending = False
        self._closed = False
        metadata = run_metadata(
            sys.argv if command_line is None else command_line,
            parameters or {},
            seed,
            origin,
            fence,
        )
        self._put(START, time.time_ns(), {"metadata": metadata, "link": link})
        atexit.register(self.close)

    def frame(
        self,
        direction: str,
        time_s: float,
        peer: SockAddr,
        raw: bytes,
        msg: MAVLinkMessage | None,
        network: int = 0,
    ) -> None:
        """The Link's on_frame hook: record one frame received or sent on a network."""
        if self._closed:
            return
        n, address = self._peers.get(peer) or self._peer(peer)
        flags = frame_flags(direction, msg is None, network)
        size = 4 + len(address) + len(raw)  # flags, length, n; address and port; frame
        head = _FRAME_HEAD.pack(FRAME, size, int(time_s * 1e9), flags, len(raw), n)
        self._append(head + address + raw)

    def event(self, time_s: float, kind: str, data: Mapping[str, object]) -> None:
        """Record an event (kind: plan, phase_started, phase_finished, vehicle_found, ...)."""
        self._put(EVENT, int(time_s * 1e9), {"kind": kind, "data": data})

    def scene(
        self,
        time_s: float,
        positions: Mapping[int, tuple[float, float]],
        goals: Mapping[int, tuple[float, float]],
        slots: Sequence[tuple[float, float]],
        references: Mapping[int, int],
        altitudes: Mapping[int, float],
    ) -> None:
        """Record what the GCS knows in one time slot: positions and goals by system id, the
        formation's slots, each vehicle's reference vehicle, each vehicle's altitude."""
        scene = {
            "positions": positions,
            "goals": goals,
            "slots": slots,
            "references": references,
            "altitudes": altitudes,
        }
        self._put(SCENE, int(time_s * 1e9), scene)

    def close(self) -> None:
        """Send what is buffered, end the writer's input and wait until it finished the file."""
        with self._lock:
            if self._closed:
                return
            if self._appending:
                self._close_pending = True
                return
            self._closed = True
            atexit.unregister(self.close)
            self._flush()
        self._writer.stdin.close()
        try:
            self._writer.wait(CLOSE_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            logger.error(
                "the writer of %s has not finished after %.0f s", self.path, CLOSE_TIMEOUT_S
            )

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _peer(self, peer: SockAddr) -> tuple[int, bytes]:
        encoded = self._peers[peer] = encode_peer(peer)
        return encoded

    def _put(self, kind: int, time_ns: int, document: object) -> None:
        if self._closed:
            return
        payload = json.dumps(jsonable(document), separators=(",", ":")).encode()
        self._append(PIPE_HEADER.pack(kind, len(payload), time_ns) + payload)

    def _append(self, entry: bytes) -> None:
        """Buffer one entry, flushing when due; one thread at a time. A close from a signal
        handler that interrupted this waits until the entry is in."""
        with self._lock:
            self._appending += 1
            try:
                if self._closed:
                    return
                self._buffer += entry
                if len(self._buffer) >= FLUSH_BYTES or time.monotonic() - self._flushed >= FLUSH_S:
                    self._flush()
            finally:
                self._appending -= 1
        if self._close_pending:
            self.close()

    def _flush(self) -> None:
        try:
            while self._buffer:
                del self._buffer[: os.write(self._pipe, self._buffer)]
        except OSError as exc:
            logger.error("recording to %s stopped: its writer process is gone (%s)", self.path, exc)
            self._closed = True
            self._buffer.clear()
        self._flushed = time.monotonic()


def _grow_pipe(fd: int) -> None:
    """Ask for a larger pipe where the system allows it (Linux); keep the default otherwise."""
    with contextlib.suppress(AttributeError, OSError):
        fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)


def finish_on_signals(
    recorder: Recorder, signals: Sequence[signal.Signals] = (signal.SIGINT, signal.SIGTERM)
) -> None:
    """On each of signals, finish the recording, then do what the signal did before: call the
    handler installed before (SIGINT's default raises KeyboardInterrupt), or exit with status
    128 + the signal's number if there was none. A signal the process was started ignoring
    (SIGINT in the background of a script) stays ignored, and the recording goes on."""
    for signum in signals:
        previous = signal.getsignal(signum)
        if previous == signal.SIG_IGN:
            continue

        def handler(number: int, frame, previous=previous) -> None:
            recorder.close()
            if callable(previous):
                previous(number, frame)
            else:
                raise SystemExit(128 + number)

        signal.signal(signum, handler)
