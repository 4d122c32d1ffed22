"""Tables as data, and the thin layer that writes them as CSV and Markdown."""

from __future__ import annotations

import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from protocol.errors import InputError


@dataclass(frozen=True)
class Table:
    """A CSV file's header and rows (numbers, strings, booleans)."""

    header: tuple[str, ...]
    rows: tuple[tuple, ...]


def markdown_table(
    header: Sequence[str], rows: Sequence[Sequence], formats: Sequence[Callable] | None = None
) -> str:
    """A GitHub Markdown table; formats[i] renders column i (default str)."""
    formats = formats or [str] * len(header)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        cells = (fmt(value) for fmt, value in zip(formats, row, strict=True))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def cost(value: float) -> str:
    """A cost (a sum of squared metres) to the metre squared, or in e-notation from 1e6."""
    return f"{value:.3g}" if abs(value) >= 1e6 else f"{value:,.0f}"


def number(value: float) -> str:
    return f"{value:.3g}"


def yes_no(value: bool) -> str:
    return "yes" if value else "no"


def _cell(value: object) -> object:
    """CSV cell: numpy scalars as Python numbers (shortest round-trip repr for floats)."""
    return value.item() if hasattr(value, "item") else value


def prepare(directory: str | Path) -> Path:
    """The output directory, created if missing, or an InputError naming the problem."""
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create output directory {directory}: {exc.strerror}") from None
    return directory


def write_outputs(directory: Path, tables: dict[str, Table], summary: str) -> list[Path]:
    """Every table as `NAME.csv` and the summary as `summary.md`; returns the paths written."""
    written = []
    for name, table in tables.items():
        path = directory / f"{name}.csv"
        with path.open("w", newline="") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(table.header)
            writer.writerows([_cell(v) for v in row] for row in table.rows)
        written.append(path)
    path = directory / "summary.md"
    path.write_text(summary)
    return [*written, path]
