"""The summary stage: the burial tables of all dives in one file (results/summary.csv)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from poseidon.survey.dive_table import COLUMNS, FLOAT_FORMAT, read_table


def run(*, tables: list[str], summary: Path) -> pd.DataFrame:
    """The dives' burial.csv ``tables``, one after the other, into ``summary``; returns it."""
    frames = [read_table(p) for p in tables]
    out = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=COLUMNS)
    out.to_csv(summary, index=False, float_format=FLOAT_FORMAT)
    return out
