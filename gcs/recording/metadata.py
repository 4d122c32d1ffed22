"""What a recording says about its run: command line, parameters, seed, geodetic origin, geofence,
versions, dialect."""

from __future__ import annotations

import hashlib
import json
import math
import platform
import re
import shlex
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, Origin, parse_origin
from protocol.mavlink import dialect
from vehicle_sim.fence import Fence, fence_from

DIALECT_XML = Path(dialect.__file__).resolve().parents[1] / f"{dialect.DIALECT}.xml"
"""protocol/formation.xml (the generated module is protocol/generated/formation.py)."""
_INCLUDE = re.compile(rb"<include>\s*([^<\s]+)\s*</include>")


def dialect_files(xml: Path = DIALECT_XML) -> list[Path]:
    """The dialect's XML followed by its includes, depth first, each once."""
    files: list[Path] = []

    def visit(path: Path) -> None:
        if path in files:
            return
        files.append(path)
        for name in _INCLUDE.findall(path.read_bytes()):
            visit(path.parent / name.decode())

    visit(xml)
    return files


def _sha256(paths: Sequence[Path]) -> str:
    digest = hashlib.sha256()
    for path in paths:
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "unknown"


def jsonable(value: object) -> object:
    """value with numpy scalars and arrays as lists and numbers, and non-finite floats as the
    strings "inf", "-inf", "nan" (JSON has no such numbers)."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if hasattr(value, "tolist"):
        return jsonable(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return str(value)


def origin_text(origin: Origin) -> str:
    """An origin as LAT,LON,ALT, exactly (what --origin and parse_origin read)."""
    return f"{origin.latitude!r},{origin.longitude!r},{origin.altitude!r}"


def fence_of(metadata: Mapping[str, str]) -> Fence | None:
    """The station's fence a recording names (None: none, or a recording made before fences)."""
    text = metadata.get("fence")
    if not text:
        return None
    try:
        return fence_from(json.loads(text), DEFAULT_ORIGIN)
    except (json.JSONDecodeError, InputError) as exc:
        raise InputError(f"the recording's fence is damaged: {exc}") from None


def origin_of(metadata: Mapping[str, str]) -> Origin:
    """The station's origin a recording names (one made before it did: the default origin);
    InputError if it is damaged."""
    text = metadata.get("origin")
    if text is None:
        return DEFAULT_ORIGIN
    try:
        return parse_origin(text)
    except InputError as exc:
        raise InputError(f"the recording's origin is damaged: {exc}") from None


def run_metadata(
    command_line: Sequence[str],
    parameters: Mapping[str, object],
    seed: int | None,
    origin: Origin = DEFAULT_ORIGIN,
    fence: Fence | None = None,
) -> dict[str, str]:
    """The "formation" metadata record (MCAP metadata values are strings); the fence in its
    local format, or "" for none."""
    files = dialect_files()
    version = re.search(rb"<version>\s*(\d+)\s*</version>", files[0].read_bytes())
    return {
        "command_line": shlex.join(command_line),
        "parameters": json.dumps(jsonable(parameters), sort_keys=True),
        "seed": "" if seed is None else str(seed),
        "origin": origin_text(origin),
        "fence": "" if fence is None else json.dumps(fence.as_local()),
        "started_utc": datetime.now(UTC).isoformat(timespec="milliseconds"),
        "formation_gcs_version": _version("formation-gcs"),
        "pymavlink_version": _version("pymavlink"),
        "mcap_version": _version("mcap"),
        "python_version": platform.python_version(),
        "dialect": dialect.DIALECT,
        "dialect_version": version.group(1).decode() if version else "",
        "dialect_xml_sha256": _sha256(files[:1]),
        "dialect_includes": " ".join(path.name for path in files[1:]),
        "dialect_includes_sha256": _sha256(files[1:]),
        "wire_protocol": dialect.WIRE_PROTOCOL_VERSION,
    }
