"""The recorder's writer process: turns the records piped by a Recorder into the MCAP file.

Run as ``python -m gcs.recording.writer FD``, the output file open as descriptor FD, records on
stdin. Decoding frames and writing MCAP cost about as much as the GCS spends receiving a frame;
here they run on another core. The process runs in a process group of its own and ignores SIGINT and
SIGTERM: it ends when its stdin does, because the recorder closed it or died, and then finishes
the file (summary and indexes). Every FLUSH_S it closes the chunk in progress and writes it out,
so a writer killed outright loses only the last moments.
"""

from __future__ import annotations

import json
import os
import select
import signal
import struct
import sys
import time
from typing import BinaryIO

from mcap.writer import CompressionType, Writer

from gcs.recording import schemas
from gcs.recording.channels import (
    encode,
    event_messages,
    location_messages,
    scene_messages,
    schema_of,
)
from gcs.recording.decoded import Decoder, Originals, topic
from gcs.recording.metadata import fence_of, origin_of
from gcs.recording.wire import (
    EVENT,
    FRAME,
    METADATA_NAME,
    RAW_ENCODING,
    RAW_LAYOUT,
    RAW_TOPIC,
    SCENE,
    START,
    network_of_flags,
    split_records,
)
from protocol.geodetic import DEFAULT_ORIGIN
from protocol.mavlink import MAVLinkMessage, dialect, frame_source, vehicle_id
from vehicle_sim.fence import Fence

CHUNK_BYTES = 512 * 1024
RAW_MESSAGE_BYTES = 64 * 1024
"""A raw message ends with the records of one read from the pipe, or at this size."""
FLUSH_S = 0.5
READ_BYTES = 1 << 20

_TIME = struct.Struct("<Q")


class McapRecording:
    """The MCAP side: channels made as their first message comes, one schema per type."""

    def __init__(self, stream: BinaryIO) -> None:
        self._mcap = Writer(stream, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._mcap.start(library="formation-gcs recorder (mcap-python)")
        self._schemas: dict[str, int] = {}
        self._channels: dict[object, int] = {}
        self._decoder = Decoder()
        self._originals = Originals()
        self._origin = DEFAULT_ORIGIN
        self._fence: Fence | None = None
        self._frames = 0
        self._raw = 0
        self._batch = bytearray()
        self._batch_start = (0, 0)  # time and index of its first frame

    def write(self, kind: int, time_ns: int, payload: bytes) -> None:
        if kind == FRAME:
            self._frame(time_ns, payload)
        elif kind == EVENT:
            self._event(time_ns, json.loads(payload))
        elif kind == SCENE:
            self._scene(time_ns, json.loads(payload))
        elif kind == START:
            self._start(json.loads(payload))

    def end_raw_message(self) -> None:
        """Write the frames gathered so far as one raw message."""
        if self._batch:
            time_ns, index = self._batch_start
            self._mcap.add_message(self._raw, time_ns, bytes(self._batch), time_ns, index)
            self._batch.clear()

    def flush(self) -> None:
        self.end_raw_message()
        self._mcap.flush()

    def finish(self) -> None:
        self.end_raw_message()
        self._mcap.finish()

    def _start(self, start: dict) -> None:
        self._mcap.add_metadata(METADATA_NAME, start["metadata"])
        self._origin = origin_of(start["metadata"])
        self._fence = fence_of(start["metadata"])
        self._mcap.flush()  # a valid MCAP start on disk at once
        schema = self._mcap.register_schema(RAW_ENCODING, RAW_ENCODING, RAW_LAYOUT.encode())
        info = {"link": start["link"], "dialect": dialect.DIALECT}
        self._raw = self._mcap.register_channel(RAW_TOPIC, RAW_ENCODING, schema, info)

    def _frame(self, time_ns: int, payload: bytes) -> None:
        if not self._batch:
            self._batch_start = (time_ns, self._frames)
        self._batch += _TIME.pack(time_ns) + payload
        self._frames += 1
        if len(self._batch) >= RAW_MESSAGE_BYTES:
            self.end_raw_message()
        flags, data = payload[0], payload[6 + payload[3] :]  # see RAW_LAYOUT
        if not self._originals(time_ns, flags, data):
            return
        decoded = self._decoder.json(data)
        if decoded is not None:
            cls, document = decoded
            source = frame_source(data)
            channel = self._decoded_channel(vehicle_id(network_of_flags(flags), source), cls)
            self._mcap.add_message(channel, time_ns, document, time_ns)

    def _decoded_channel(self, system_id: int, cls: type[MAVLinkMessage]) -> int:
        key = (system_id, cls.id)
        channel = self._channels.get(key)
        if channel is None:
            schema = self._schema(schemas.message_schema(cls))
            channel = self._channels[key] = self._mcap.register_channel(
                topic(system_id, cls.msgname), "json", schema
            )
        return channel

    def _event(self, time_ns: int, event: dict) -> None:
        for topic_, document in event_messages(time_ns, event["kind"], event["data"]):
            self._message(topic_, time_ns, document)

    def _scene(self, time_ns: int, scene: dict) -> None:
        positions = _points(scene["positions"])
        goals = _points(scene["goals"])
        slots = [tuple(p) for p in scene["slots"]]
        references = {int(s): int(r) for s, r in scene["references"].items()}
        altitudes = {int(s): float(a) for s, a in scene["altitudes"].items()}
        for topic_, document in [
            *scene_messages(
                time_ns, positions, goals, slots, references, altitudes, self._fence, self._origin
            ),
            *location_messages(time_ns, positions, self._origin, altitudes),
        ]:
            self._message(topic_, time_ns, document)

    def _message(self, topic_: str, time_ns: int, document: object) -> None:
        channel = self._channels.get(topic_)
        if channel is None:
            channel = self._channels[topic_] = self._mcap.register_channel(
                topic_, "json", self._schema(schema_of(topic_))
            )
        self._mcap.add_message(channel, time_ns, encode(document), time_ns)

    def _schema(self, schema: dict) -> int:
        """The id of a jsonschema, registered under its title the first time."""
        name = schema["title"]
        if name not in self._schemas:
            data = schemas.encode(schema)
            self._schemas[name] = self._mcap.register_schema(name, "jsonschema", data)
        return self._schemas[name]


def _points(points: dict) -> dict[int, tuple[float, float]]:
    return {int(s): (float(p[0]), float(p[1])) for s, p in points.items()}


def run(source_fd: int, stream: BinaryIO) -> None:
    """Write every record read from source_fd until it ends, flushing every FLUSH_S."""
    recording = McapRecording(stream)
    buffer = bytearray()
    flushed = time.monotonic()
    while True:
        readable, _, _ = select.select([source_fd], [], [], FLUSH_S)
        if readable:
            data = os.read(source_fd, READ_BYTES)
            if not data:
                break
            buffer += data
            for record in split_records(buffer):
                recording.write(*record)
            recording.end_raw_message()
        if time.monotonic() - flushed >= FLUSH_S:
            recording.flush()
            flushed = time.monotonic()
    recording.finish()


def main(argv: list[str]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    with os.fdopen(int(argv[0]), "wb") as stream:
        run(sys.stdin.fileno(), stream)


if __name__ == "__main__":
    main(sys.argv[1:])
