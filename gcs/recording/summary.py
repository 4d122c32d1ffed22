"""The summary of a recording: duration, vehicles, phases with their figures, frame counts."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from datetime import UTC, datetime

from gcs.evaluation.report import REPORT_NAMES
from gcs.output.tables import format_table
from gcs.recording.reader import Event, Recording
from gcs.recording.wire import RawFrame, network_of_flags
from protocol.mavlink import dialect, frame_source, is_vehicle_sysid, vehicle_id, vehicle_name

REPORT_FIELDS = REPORT_NAMES
"""gcs.evaluation.report.PhaseReport's figures, shown when phase_finished events carry them."""
SYSTEM_KEYS = ("vehicle", "system", "sysid", "system_id")
"""Where vehicle_found and vehicle_lost events may put the vehicle's id (ours: "vehicle", the
swarm-wide id; "sysid" in recordings made before it; the others: other tools')."""
FAULT_EVENTS = ("vehicle_lost", "vehicle_exited", "vehicle_admitted", "replanned")
FAILSAFE_WORD = "failsafe"
"""A vehicle's STATUSTEXT with this word: its failsafe entered or left."""


@dataclass
class PhaseSpan:
    """A phase from its phase_started to its phase_finished event (either may be missing)."""

    name: str
    start_ns: int | None = None
    end_ns: int | None = None
    figures: dict = field(default_factory=dict)


def phases(events: list[Event]) -> list[PhaseSpan]:
    """Phases in order of their first event, matched by phase number (else name)."""
    spans: list[PhaseSpan] = []
    running: dict[object, PhaseSpan] = {}
    for event in events:
        if event.kind not in ("phase_started", "phase_finished"):
            continue
        key = event.data.get("phase", event.data.get("name"))
        span = running.get(key)
        if event.kind == "phase_started" or span is None:
            span = PhaseSpan(str(event.data.get("name", f"phase {key}")))
            spans.append(span)
            running[key] = span
        if event.kind == "phase_started":
            span.start_ns = event.time_ns
        else:
            span.end_ns, span.figures = event.time_ns, event.data
            del running[key]
    return spans


def frame_type(data: bytes) -> str:
    """The message type a frame's header names, or what is wrong with the frame."""
    if len(data) >= 10 and data[0] == dialect.PROTOCOL_MARKER_V2:
        msgid = int.from_bytes(data[7:10], "little")
        cls = dialect.mavlink_map.get(msgid)
        return cls.msgname if cls else f"unknown id {msgid}"
    if len(data) >= 6 and data[0] == dialect.PROTOCOL_MARKER_V1:
        return f"MAVLink 1 (id {data[5]})"
    return f"not MAVLink (first byte 0x{data[0]:02x})" if data else "empty"


def frame_counts(frames: list[RawFrame]) -> list[list]:
    """Per message type: frames received and accepted, datagrams sent (relays included)."""
    received = Counter(frame_type(f.data) for f in frames if not f.tx and not f.dropped)
    sent = Counter(frame_type(f.data) for f in frames if f.tx and not f.dropped)
    return [[name, received[name], sent[name]] for name in sorted(received | sent)]


def refused_counts(frames: list[RawFrame]) -> list[list]:
    """Frames the link dropped, by what their header says and where they came from."""
    refused = Counter(
        (frame_type(f.data), f"{f.peer[0]}:{f.peer[1]}") for f in frames if f.dropped and not f.tx
    )
    return [[what, peer, n] for (what, peer), n in sorted(refused.items())]


VEHICLE_HEADERS = ["system", "autopilot", "mode", "armed", "alt (m)", "batt (%)", "first (s)",
                   "last (s)", "frames", "missing", "found", "lost"]  # fmt: skip
"""The vehicles table: its state at its last frames, then its link's quality (frames heard,
frames missing from its sequence numbers, found and lost events)."""
_LAST = ("HEARTBEAT", "GLOBAL_POSITION_INT", "SYS_STATUS")
"""The messages whose last one gives a vehicle's state in the table."""


@dataclass
class _Heard:
    first_ns: int
    last_ns: int
    frames: int = 0
    missing: int = 0
    sequence: dict[int, int] = field(default_factory=dict)
    """The last sequence number of each of its components."""
    last: dict[str, bytes] = field(default_factory=dict)

    def add(self, frame: RawFrame) -> None:
        data = frame.data
        self.last_ns, self.frames = frame.time_ns, self.frames + 1
        component, seq = _component_and_sequence(data)
        before = self.sequence.get(component)
        if before is not None:
            self.missing += (seq - before - 1) % 256
        self.sequence[component] = seq
        kind = frame_type(data)
        if kind in _LAST:
            self.last[kind] = data


def vehicle_rows(recording: Recording) -> list[list]:
    """Per vehicle heard (its system id, "NETWORK:SYSID" beyond the first network), as
    VEHICLE_HEADERS: its autopilot, mode, armed, altitude and battery as its last HEARTBEAT,
    GLOBAL_POSITION_INT and SYS_STATUS said, then first and last frame (s), frames, frames
    missing, found and lost events."""
    seen: dict[int, _Heard] = {}
    for frame in recording.frames:
        if frame.tx or frame.dropped or not is_vehicle_sysid(frame_source(frame.data)):
            continue
        key = vehicle_id(network_of_flags(frame.flags), frame_source(frame.data))
        seen.setdefault(key, _Heard(frame.time_ns, frame.time_ns)).add(frame)
    events = Counter(
        (e.kind, _system(e.data))
        for e in recording.events
        if e.kind in ("vehicle_found", "vehicle_lost")
    )
    return [
        [
            vehicle_name(s),
            *_state(heard.last),
            _seconds(recording, heard.first_ns),
            _seconds(recording, heard.last_ns),
            heard.frames,
            heard.missing,
            events["vehicle_found", s],
            events["vehicle_lost", s],
        ]
        for s, heard in sorted(seen.items())
    ]


def _component_and_sequence(data: bytes) -> tuple[int, int]:
    """A frame's component id and sequence number, from its header (MAVLink 2 or 1)."""
    if data[0] == dialect.PROTOCOL_MARKER_V2:
        return data[6], data[4]
    return data[4], data[2]


def _state(last: dict[str, bytes]) -> list[object]:
    """Autopilot, mode, armed, altitude (m) and battery (%) from its last frames ("-": none)."""
    beat, position, status = (_decoded(last.get(kind)) for kind in _LAST)
    state: list[object] = ["-"] * 5
    if beat is not None:
        entry = dialect.enums["MAV_AUTOPILOT"].get(beat.autopilot)
        state[0] = entry.name.removeprefix("MAV_AUTOPILOT_").lower() if entry else beat.autopilot
        state[1] = beat.custom_mode
        state[2] = "yes" if beat.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED else "no"
    if position is not None:
        state[3] = round(position.relative_alt / 1000, 2)
    if status is not None and status.battery_remaining >= 0:
        state[4] = status.battery_remaining
    return state


def _decoded(data: bytes | None):
    """A frame decoded (None: none, or it does not decode)."""
    if data is None:
        return None
    try:
        return dialect.MAVLink(None).decode(bytearray(data))
    except dialect.MAVError:  # a damaged frame: the table says "-"
        return None


def is_fault(event: Event) -> bool:
    """A vehicle lost, exited, admitted, a re-plan, or a vehicle's failsafe entered or left."""
    if event.kind == "vehicle_status":
        return FAILSAFE_WORD in str(event.data.get("text", ""))
    return event.kind in FAULT_EVENTS


def fault_rows(recording: Recording) -> list[list]:
    """Every fault in time order: time (s), what, system, details."""
    rows = []
    for event in recording.events:
        if not is_fault(event):
            continue
        details = {
            k: _rounded(v)
            for k, v in event.data.items()
            if k not in SYSTEM_KEYS and v not in ([], False)
        }
        text = ", ".join(f"{k}={v}" for k, v in details.items())
        system = _system(event.data)
        rows.append([_seconds(recording, event.time_ns), event.kind, system or "-", text])
    return rows


def _rounded(value: object) -> object:
    return round(value, 3) if isinstance(value, float) else value


def link_counters(recording: Recording) -> dict | None:
    """The station's link counters at the end of the run (its last link_summary event)."""
    summaries = [e.data for e in recording.events if e.kind == "link_summary"]
    return summaries[-1] if summaries else None


def _system(data: dict) -> object:
    """The system id a vehicle event is about."""
    return next((data[k] for k in SYSTEM_KEYS if k in data), None)


def _seconds(recording: Recording, time_ns: int | None) -> float | str:
    return "-" if time_ns is None else round((time_ns - recording.start_ns) / 1e9, 3)


def _origin(recording: Recording) -> str:
    o = recording.origin
    said = "" if "origin" in recording.metadata else " (not recorded: the default)"
    return f"latitude {o.latitude}, longitude {o.longitude}, altitude {o.altitude} m{said}"


def overlapping(spans: list[PhaseSpan], low: int, high: int) -> list[PhaseSpan]:
    """The spans that overlap the times low..high (ns)."""
    return [
        s
        for s in spans
        if (s.start_ns is None or s.start_ns <= high) and (s.end_ns is None or s.end_ns >= low)
    ]


def phase_rows(recording: Recording, spans: list[PhaseSpan]) -> tuple[list[str], list[list]]:
    shown = [f for f in REPORT_FIELDS if any(f in span.figures for span in spans)]
    headers = ["phase", "start (s)", "end (s)", *shown]
    rows = [
        [span.name, _seconds(recording, span.start_ns), _seconds(recording, span.end_ns)]
        + [span.figures.get(f, "-") for f in shown]
        for span in spans
    ]
    return headers, rows


def summary(
    recording: Recording,
    spans: list[PhaseSpan],
    window: tuple[float | None, float | None] = (None, None),
) -> str:
    """The summary as text: a few lines about the run, then tables; spans: the phases shown."""
    meta = recording.metadata
    started = datetime.fromtimestamp(recording.start_ns / 1e9, UTC)
    state = "finished" if recording.finished else "not finished"
    lines = [f"recording: {recording.path} ({state})"]
    if recording.end_ns:
        lines.append(
            f"started: {started:%Y-%m-%d %H:%M:%S} UTC, duration {recording.duration_s:.3f} s"
        )
    else:
        lines.append("no messages")
    if window != (None, None):
        low, high = window
        lines.append(f"window: {low or 0:g} s to {'end' if high is None else f'{high:g} s'}")
    if meta:
        lines += [
            f"command line: {meta.get('command_line', '')}",
            f"seed: {meta.get('seed') or '-'}, parameters: {meta.get('parameters', '{}')}",
            f"origin: {_origin(recording)}",
            f"versions: formation-gcs {meta.get('formation_gcs_version')}, pymavlink "
            f"{meta.get('pymavlink_version')}, dialect {meta.get('dialect')} "
            f"(version {meta.get('dialect_version')}, "
            f"xml sha256 {meta.get('dialect_xml_sha256', '')[:12]})",
        ]
    if recording.link:
        lines.append(f"link: {recording.link}")
    vehicles = vehicle_rows(recording)
    lines += ["", f"vehicles: {len(vehicles)}"]
    if vehicles:
        lines.append(format_table(VEHICLE_HEADERS, vehicles))
    headers, rows = phase_rows(recording, spans)
    lines += ["", f"phases: {len(rows)}"]
    if rows:
        lines.append(format_table(headers, rows))
    frames = recording.frames
    received = sum(not f.tx and not f.dropped for f in frames)
    sent = sum(f.tx and not f.dropped for f in frames)
    refused = refused_counts(frames)
    lines += [
        "",
        f"frames: {len(frames)} (received {received}, sent {sent}, refused "
        f"{sum(row[-1] for row in refused)})",
    ]
    if received or sent:
        lines.append(format_table(["type", "received", "sent"], frame_counts(frames)))
    if refused:
        lines += ["", "refused frames:", format_table(["header says", "from", "frames"], refused)]
    faults = fault_rows(recording)
    lines += ["", f"faults: {len(faults)}"]
    if faults:
        lines.append(format_table(["time (s)", "what", "system", "details"], faults))
    counters = link_counters(recording)
    if counters is not None:
        lines.append(f"link counters: {json.dumps(counters)}")
    kinds = Counter(e.kind for e in recording.events)
    lines += ["", "events: " + (", ".join(f"{k} {n}" for k, n in kinds.items()) or "none")]
    return "\n".join(lines)
