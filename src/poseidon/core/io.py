"""Small file helpers shared by the stages: JSON with numpy values, atomic writes."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


def _default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json(path: str | Path, data: dict) -> Path:
    """Write ``data`` as indented JSON through a temporary file, so a crash leaves no half file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, default=_default)
        fh.write("\n")
    os.replace(tmp, path)
    return path


def read_json(path: str | Path) -> dict:
    with open(path) as fh:
        return json.load(fh)


def upstream_status(*docs: dict) -> str:
    """``"ok"``, or the first failure among stage files' contents as ``"<stage>: <reason>"``."""
    for doc in docs:
        status = doc.get("status", "ok")
        if status != "ok":
            return status if ":" in status else f"{doc.get('stage', 'upstream')}: {status}"
    return "ok"
