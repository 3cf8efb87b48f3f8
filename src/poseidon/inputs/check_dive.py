"""The check_dive stage: the dive's checked settings and objects, and those skipped with why."""

from __future__ import annotations

from pathlib import Path

from poseidon.core.io import write_json


def run(*, content: dict, report: Path) -> Path:
    """Write the dive's check (``Dive.report()``, made when the DAG was built) to ``report``
    (input_report.json)."""
    return write_json(report, content)
