"""The fetch_models stage: the foundation models' weights into the models folder, once, on a
machine with internet (runs never download)."""

from __future__ import annotations

import sys
from pathlib import Path

from poseidon.core.io import write_json
from poseidon.inputs.models import fetch


def run(*, models: list[tuple[str, str, str]], fetched: Path) -> Path:
    """Fetch each ``(kind, model id, models folder)`` of ``models``; list them in ``fetched``."""
    done = []
    for kind, model, folder in models:
        path = fetch(kind, model, folder)
        done.append({"kind": kind, "model": model, "path": str(path)})
        print(f"{kind}: {model} in {path}", file=sys.stderr)
    return write_json(fetched, {"models": done})
