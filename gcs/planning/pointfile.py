"""Reading x,y points from JSON or CSV files (slots of a formation, start positions)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from protocol.errors import InputError


def read_points(path: str | Path) -> tuple[list, int | None]:
    """The points of a JSON or CSV file and the index marked as leading (None if none).

    JSON: a list of [x, y], or {"slots" (or "positions"): [[x, y], ...], "leading_slot": k}.
    CSV: rows x,y with an optional header line; a non-zero third column marks the leading row.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or str(exc)
        raise InputError(f"cannot read {path}: {reason}") from None
    if path.suffix.lower() == ".json":
        return _from_json(path.name, text)
    return _from_csv(path.name, text)


def _from_json(name: str, text: str) -> tuple[list, int | None]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{name}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    if not isinstance(data, dict):
        return data, None
    points = data.get("slots", data.get("positions"))
    if points is None:
        raise InputError(f'{name}: expected a "slots" or "positions" list')
    leading = data.get("leading_slot")
    if leading is not None and not isinstance(leading, int):
        raise InputError(f"{name}: leading_slot must be an integer")
    return points, leading


def _from_csv(name: str, text: str) -> tuple[list, int | None]:
    rows = [row for row in csv.reader(text.splitlines()) if any(c.strip() for c in row)]
    if rows and not _is_number(rows[0][0]):
        rows = rows[1:]
    if any(len(row) < 2 for row in rows):
        raise InputError(f"{name}: every row needs two coordinates x,y")
    marked = [i for i, row in enumerate(rows) if len(row) > 2 and row[2].strip() not in ("", "0")]
    if len(marked) > 1:
        raise InputError(f"{name}: more than one row is marked as the leading slot")
    points = [[c.strip() for c in row[:2]] for row in rows]
    return points, marked[0] if marked else None


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
