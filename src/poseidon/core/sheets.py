"""CSV sheets written by users (objects.csv, nav.csv): column checks and typed rows."""

from __future__ import annotations

import difflib
import math
from pathlib import Path

import pandas as pd

from poseidon.core.schemas import load_schema, property_types, schema_errors


class SheetError(ValueError):
    """A sheet that cannot be read at all (missing file, missing or misspelt column)."""


def read_sheet(path: Path, schema: str) -> pd.DataFrame:
    """Read a CSV as strings and check its header against the schema's columns.

    A missing required column is reported with the closest unknown header as a likely
    misspelling, so ``cad_modle`` reads as "did you mean cad_model".
    """
    if not path.is_file():
        raise SheetError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise SheetError(f"{path}: not a readable CSV file ({exc})") from exc
    df.columns = [c.strip() for c in df.columns]
    sch = load_schema(schema)
    known = set(sch.get("properties", {}))
    missing = [c for c in sch.get("required", []) if c not in df.columns]
    if missing:
        unknown = [c for c in df.columns if c not in known]
        hints = []
        for col in missing:
            close = difflib.get_close_matches(col, unknown, n=1, cutoff=0.6)
            hints.append(f"'{col}'" + (f" (found '{close[0]}': misspelt?)" if close else ""))
        raise SheetError(
            f"{path}: missing required column {', '.join(hints)}; "
            f"expected columns {sch.get('required', [])}, found {list(df.columns)}"
        )
    return df


def _coerce(value: str, jtype: str | list) -> object:
    types = jtype if isinstance(jtype, list) else [jtype]
    if "number" in types or "integer" in types:
        try:
            num = float(value)
        except ValueError:
            return value
        return num if math.isfinite(num) else value
    return value


def typed_rows(df: pd.DataFrame, schema: str, path: Path) -> list[tuple[dict, list[str]]]:
    """Each row as a dict typed by the schema, with the errors found in it.

    Empty cells are dropped so optional columns may be left blank. Errors name the file and
    its line number (the header is line 1).
    """
    types = property_types(schema)
    out = []
    for i, rec in enumerate(df.to_dict(orient="records")):
        row = {k: _coerce(v.strip(), types.get(k, "string")) for k, v in rec.items() if v.strip()}
        where = f"{path} line {i + 2}"
        out.append((row, schema_errors(row, schema, where)))
    return out
