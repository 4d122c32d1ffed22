"""JSON schemas of the recording's JSON channels: one per dialect message, events, scenes."""

from __future__ import annotations

import json

from protocol.mavlink import MAVLinkMessage, dialect

_INTEGERS = {
    "uint8_t": (0, 2**8 - 1),
    "uint16_t": (0, 2**16 - 1),
    "uint32_t": (0, 2**32 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
_NUMBER = {"type": ["number", "null"], "description": "NaN and infinities are null"}

HEADER = {
    "type": "object",
    "description": "The frame's MAVLink 2 header",
    "properties": {
        "system_id": {"type": "integer", "minimum": 0, "maximum": 255},
        "component_id": {"type": "integer", "minimum": 0, "maximum": 255},
        "sequence": {"type": "integer", "minimum": 0, "maximum": 255},
        "signed": {"type": "boolean"},
    },
}


def _value(ctype: str) -> dict:
    if ctype in _INTEGERS:
        low, high = _INTEGERS[ctype]
        return {"type": "integer", "minimum": low, "maximum": high}
    if ctype == "char":
        return {"type": "string"}
    return dict(_NUMBER)


def _field(cls: type[MAVLinkMessage], name: str, ctype: str, length: int) -> dict:
    if ctype == "char":
        schema = {"type": "string", "maxLength": max(length, 1)}
    elif length:
        schema = {"type": "array", "items": _value(ctype), "maxItems": length}
    else:
        schema = _value(ctype)
    notes = [f"{ctype}[{length}]" if length else ctype]
    if unit := cls.fieldunits_by_name.get(name):
        notes.append(f"unit {unit}")
    if enum := cls.fieldenums_by_name.get(name):
        kind = "bitmask" if cls.fielddisplays_by_name.get(name) == "bitmask" else "enum"
        notes.append(f"{kind} {enum}")
    schema["description"] = ", ".join(notes)
    return schema


def message_schema(cls: type[MAVLinkMessage]) -> dict:
    """The jsonschema of a decoded message: its fields, in the XML's order, plus the header."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = {
        name: _field(cls, name, ctype, lengths[name])
        for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True)
    }
    return {
        "title": f"mavlink.{cls.msgname}",
        "description": f"MAVLink message {cls.msgname} (id {cls.id}), dialect {dialect.DIALECT}",
        "type": "object",
        "properties": {"header": HEADER, **fields},
        "required": ["header", *cls.fieldnames],
    }


_POINT = {
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}},
    "required": ["x", "y"],
}
_VEHICLE = {
    "type": "integer",
    "minimum": 0,
    "description": "The vehicle's id in the station: its MAVLink system id, or a swarm-wide id",
}


def _list_of(description: str, **properties: dict) -> dict:
    item = {"type": "object", "properties": properties, "required": list(properties)}
    return {"type": "array", "items": item, "description": description}


SCENE = {
    "title": "formation.Scene",
    "description": "What the GCS knows in one time slot (local frame, metres, x north, y east)",
    "type": "object",
    "properties": {
        "positions": _list_of(
            "Vehicle positions, with z the altitude above its home",
            system=_VEHICLE,
            **_POINT["properties"],
            z={"type": "number"},
        ),
        "goals": _list_of("Goal of each vehicle", system=_VEHICLE, **_POINT["properties"]),
        "slots": _list_of("Slots of the current formation", **_POINT["properties"]),
        "references": _list_of(
            "Reference vehicle of each vehicle", system=_VEHICLE, reference=_VEHICLE
        ),
    },
    "required": ["positions", "goals", "slots", "references"],
}

EVENT = {
    "title": "formation.Event",
    "description": "Something the GCS did or saw: plan, phase_started, phase_finished, "
    "vehicle_found, vehicle_lost, refused, ...",
    "type": "object",
    "properties": {"kind": {"type": "string"}, "data": {"type": "object"}},
    "required": ["kind", "data"],
}


def encode(schema: dict) -> bytes:
    return json.dumps(schema, separators=(",", ":")).encode()
