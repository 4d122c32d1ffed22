"""The ground station's results as a table or as JSON (`formation gcs` and `formation launch`)."""

from __future__ import annotations

from collections.abc import Sequence

from gcs.evaluation.report import REPORT_NAMES
from gcs.output.tables import format_table
from gcs.station import PhaseResult

COLUMNS = (*REPORT_NAMES, "wall_s")


def results_json(results: Sequence[PhaseResult], log: str | None) -> dict:
    """{"phases": [{name, wall_s, and the PhaseReport fields}], "log": the recording's path}."""
    return {"phases": [r.as_dict() for r in results], "log": log}


def results_table(results: Sequence[PhaseResult]) -> str:
    """One row per phase."""
    rows = [[r.report.name, *(r.as_dict()[c] for c in COLUMNS)] for r in results]
    return format_table(["phase", *COLUMNS], rows)
