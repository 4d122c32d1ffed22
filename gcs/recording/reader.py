"""Reading a recording back: its raw frames, events, scenes and metadata.

The data section is scanned record by record (the mcap package parses each record it meets;
here the messages of the decoded channels are skipped unread, which is what makes reading fast),
and the mcap package's record classes parse the few records kept whole. A truncated or damaged
file gives whatever can be read, and ``problems`` says what is missing.
"""

from __future__ import annotations

import dataclasses
import io
import json
import mmap
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Metadata

from gcs.recording.metadata import origin_of
from gcs.recording.wire import (
    EVENT,
    EVENTS_TOPIC,
    FRAME,
    METADATA_NAME,
    RAW_TOPIC,
    SCENE,
    SCENE_TOPIC,
    RawFrame,
    parse_entries,
)
from protocol.errors import InputError
from protocol.geodetic import Origin

MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
_WANTED = {RAW_TOPIC: FRAME, EVENTS_TOPIC: EVENT, SCENE_TOPIC: SCENE}
_DAMAGE = (
    struct.error,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    McapError,
    zstandard.ZstdError,
    RuntimeError,  # lz4's
)

Point = tuple[float, float]


@dataclass(frozen=True)
class Event:
    time_ns: int
    kind: str
    data: dict


@dataclass(frozen=True)
class Scene:
    """One time slot as the GCS knew it: positions and goals by system id, the formation's slots,
    each vehicle's reference vehicle."""

    time_ns: int
    positions: dict[int, Point]
    goals: dict[int, Point]
    slots: list[Point]
    references: dict[int, int]
    altitudes: dict[int, float] = field(default_factory=dict)
    """Each vehicle's altitude above its home (none in a recording made before altitudes)."""


@dataclass
class Recording:
    """What a recording holds. Times are ns since the Unix epoch; start_ns is the first
    message's, and relative times (a window's bounds) count from it."""

    path: Path
    metadata: dict[str, str] = field(default_factory=dict)
    link: str = ""
    frames: list[RawFrame] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    scenes: list[Scene] = field(default_factory=list)
    start_ns: int = 0
    end_ns: int = 0
    finished: bool = False
    problems: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def origin(self) -> Origin:
        """The station's geodetic origin, around which its locations were given."""
        return origin_of(self.metadata)


def bounds(recording: Recording, from_s: float | None, to_s: float | None) -> tuple[int, int]:
    """The times (ns) from_s and to_s seconds after the start; None: the start, the end."""
    low = recording.start_ns + (0 if from_s is None else round(from_s * 1e9))
    high = recording.end_ns if to_s is None else recording.start_ns + round(to_s * 1e9)
    return low, high


def window(recording: Recording, from_s: float | None, to_s: float | None) -> Recording:
    """The frames, events and scenes between from_s and to_s seconds after the start."""
    low, high = bounds(recording, from_s, to_s)

    def inside(items: list) -> list:
        return [item for item in items if low <= item.time_ns <= high]

    return dataclasses.replace(
        recording,
        frames=inside(recording.frames),
        events=inside(recording.events),
        scenes=inside(recording.scenes),
    )


def read_recording(path: str | Path) -> Recording:
    """Read a recording; InputError if the file cannot be read or is not MCAP at all."""
    path = Path(path)
    try:
        with open(path, "rb") as file:
            if os.fstat(file.fileno()).st_size < len(MAGIC):
                raise InputError(f"{path} is empty or too short to be an MCAP file")
            with mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ) as data:
                if data[: len(MAGIC)] != MAGIC:
                    raise InputError(f"{path} is not an MCAP file")
                return _Scan(path, data).run()
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None


class _Scan:
    def __init__(self, path: Path, data: mmap.mmap) -> None:
        self.data = data
        self.recording = Recording(path)
        self.kinds: dict[int, int] = {}
        self.peers: dict[bytes, tuple[str, int]] = {}
        self.times: list[int] = []

    def run(self) -> Recording:
        data, size, position = self.data, len(self.data), len(MAGIC)
        recording = self.recording
        while True:
            if position == size:
                recording.problems.append(
                    "the file ends without its summary: the recording was not finished "
                    "(its recorder was killed, or still runs)"
                )
                break
            if position + _RECORD.size > size:
                self._cut_off(position, size)
                break
            opcode, length = _RECORD.unpack_from(data, position)
            body, end = position + _RECORD.size, position + _RECORD.size + length
            if end > size:
                self._cut_off(position, size)
                break
            if opcode == Opcode.DATA_END:
                recording.finished = True
                break
            if opcode == 0:
                recording.problems.append(f"damaged at byte {position} (a zero record): stopped")
                break
            self._record(opcode, data[body:end], position)
            position = end
        if self.times:
            recording.start_ns, recording.end_ns = min(self.times), max(self.times)
        return recording

    def _cut_off(self, position: int, size: int) -> None:
        self.recording.problems.append(
            f"the file is cut off inside a record at byte {position} of {size}: the recording "
            "was not finished (its recorder was killed, or still runs), or the file is truncated"
        )

    def _record(self, opcode: int, body: bytes, position: int) -> None:
        try:
            if opcode == Opcode.CHUNK:
                self._chunk(Chunk.read(_stream(body)), position)
            elif opcode == Opcode.CHANNEL:
                self._channel(body)
            elif opcode == Opcode.METADATA:
                metadata = Metadata.read(_stream(body))
                if metadata.name == METADATA_NAME:
                    self.recording.metadata = metadata.metadata
        except _DAMAGE as exc:
            reason = str(exc) or type(exc).__name__
            self.recording.problems.append(f"the record at byte {position} is damaged ({reason})")

    def _chunk(self, chunk: Chunk, position: int) -> None:
        if chunk.compression == "zstd":
            records = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            records = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            records = chunk.data
        else:
            raise ValueError(f"unknown compression {chunk.compression!r}")
        if chunk.uncompressed_crc and zlib.crc32(records) != chunk.uncompressed_crc:
            raise ValueError("its CRC does not match: its messages are skipped")
        self._messages(records)
        self.times += (chunk.message_start_time, chunk.message_end_time)

    def _channel(self, body: bytes) -> None:
        channel = Channel.read(_stream(body))
        kind = _WANTED.get(channel.topic)
        if kind is not None:
            self.kinds[channel.id] = kind
        if kind == FRAME:
            self.recording.link = channel.metadata.get("link", "")

    def _messages(self, records: bytes) -> None:
        """The records of a chunk: keep raw frames, events and scenes; skip the rest unread."""
        kinds, peers, frames = self.kinds, self.peers, self.recording.frames
        unpack_record, unpack_message = _RECORD.unpack_from, _MESSAGE.unpack_from
        position, size = 0, len(records)
        while position < size:
            opcode, length = unpack_record(records, position)
            body = position + _RECORD.size
            position = body + length
            if position > size:
                raise ValueError("a record overruns its chunk")
            if opcode == Opcode.MESSAGE:
                channel_id, _, log_time, _ = unpack_message(records, body)
                kind = kinds.get(channel_id)
                if kind == FRAME:
                    frames += parse_entries(records[body + 22 : position], peers)
                elif kind is not None:
                    self._json(kind, log_time, records[body + 22 : position])
            elif opcode == Opcode.CHANNEL:
                self._channel(records[body:position])

    def _json(self, kind: int, time_ns: int, payload: bytes) -> None:
        document = json.loads(payload)
        if kind == EVENT:
            self.recording.events.append(Event(time_ns, document["kind"], document["data"]))
        else:
            self.recording.scenes.append(
                Scene(
                    time_ns,
                    positions=_by_system(document["positions"]),
                    goals=_by_system(document["goals"]),
                    slots=[(p["x"], p["y"]) for p in document["slots"]],
                    references={r["system"]: r["reference"] for r in document["references"]},
                    altitudes={p["system"]: p["z"] for p in document["positions"] if "z" in p},
                )
            )


def _by_system(points: list[dict]) -> dict[int, Point]:
    return {p["system"]: (p["x"], p["y"]) for p in points}


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))
