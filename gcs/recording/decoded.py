"""Frames decoded to the JSON of the per-type channels, and which frames get decoded."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from operator import itemgetter

from gcs.recording.wire import DROPPED, TX
from protocol.mavlink import MAVLinkMessage, dialect, frame_header, frame_source

_encode = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode


def topic(system: int, msgname: str) -> str:
    """The decoded channel of a message type from one system: its swarm-wide id (the frame's
    source system id, plus 256 × its network beyond the first, `protocol.mavlink.vehicle_id`)."""
    return f"/mavlink/{system}/{msgname}"


class Originals:
    """Picks each distinct frame once: every frame the link accepted, and every frame the GCS
    sent itself, but not relays (a sent frame from a system heard on the link) nor the copies of
    one broadcast or relay to several addresses (same time and bytes as the frame before)."""

    def __init__(self) -> None:
        self._heard: set[int] = set()
        self._last_tx: tuple[int, bytes] | None = None

    def __call__(self, time_ns: int, flags: int, data: bytes) -> bool:
        """Whether to keep a frame, given its time, flags and bytes (as in a RawFrame)."""
        if flags & DROPPED:
            return False
        source = frame_source(data)
        if not flags & TX:
            self._heard.add(source)
            return True
        sent, self._last_tx = self._last_tx, (time_ns, data)
        return sent != self._last_tx and source not in self._heard


class Decoder:
    """Decodes frames the link accepted (their CRC and signature are checked) to JSON.

    Messages without arrays or chars, most of the traffic, are unpacked straight from the
    payload with the dialect's struct layout and formatted with a template made per type; the
    others go through pymavlink's decode and the json module."""

    def __init__(self) -> None:
        self._mav = dialect.MAVLink(None)
        self._layouts: dict[int, _Layout | None] = {}

    def json(self, data: bytes) -> tuple[type[MAVLinkMessage], bytes] | None:
        """The message class and {"header": {...}, field: value, ...} of a frame, with NaN and
        infinities as null; None if it cannot be decoded."""
        header = frame_header(data)
        layout = self._layouts.get(header.msgid, _UNKNOWN)
        if layout is _UNKNOWN:
            layout = self._layouts[header.msgid] = _layout(header.msgid)
        if layout is None:
            return None
        source, component, sequence, _, payload, signed = header
        if layout.template is not None:
            unpacker = layout.cls.unpacker
            payload = payload.ljust(unpacker.size, b"\0")[: unpacker.size]
            values = layout.in_xml_order(unpacker.unpack(payload))
            text = layout.template % (source, component, sequence, _BOOLEAN[signed], *values)
            if "nan" not in text and "inf" not in text:  # else a non-finite float: below
                return layout.cls, text.encode()
        else:
            try:
                msg = self._mav.decode(bytearray(data))
            except Exception:  # an accepted frame should decode; never stop recording for one
                return None
            values = [getattr(msg, name) for name in layout.names]
        fields = {"system_id": source, "component_id": component, "sequence": sequence}
        document = {"header": fields | {"signed": signed}}
        document |= zip(layout.names, values, strict=True)
        try:
            return layout.cls, _encode(document).encode()
        except (ValueError, TypeError):
            return layout.cls, _encode(_clean(document)).encode()


_BOOLEAN = ("false", "true")
_UNKNOWN = object()
_HEADER = '{"header":{"system_id":%d,"component_id":%d,"sequence":%d,"signed":%s}'


@dataclass(frozen=True)
class _Layout:
    cls: type[MAVLinkMessage]
    names: tuple[str, ...]
    template: str | None
    """The JSON with %d and %r for the header and the fields; None: decode with pymavlink."""
    in_xml_order: Callable[[tuple], tuple]
    """The fields of struct.unpack (wire order) in the XML's order."""


def _layout(msgid: int) -> _Layout | None:
    cls = dialect.mavlink_map.get(msgid)
    if cls is None:
        return None
    names = tuple(cls.fieldnames)
    order = itemgetter(*cls.orders) if len(names) > 1 else lambda wire: wire
    if any(cls.array_lengths) or "char" in cls.fieldtypes:
        return _Layout(cls, names, None, order)
    fields = "".join(
        f',"{name}":{"%r" if ctype in ("float", "double") else "%d"}'
        for name, ctype in zip(names, cls.fieldtypes, strict=True)
    )
    return _Layout(cls, names, _HEADER + fields + "}", order)


def _clean(value: object) -> object:
    """value with non-finite floats as None and bytes as lists of ints."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
