"""The check_object stage: one object's checked and resolved inputs (input.json)."""

from __future__ import annotations

from pathlib import Path

from poseidon.core.io import write_json


def run(*, content: dict, manifest: Path) -> Path:
    """Write the object's manifest (``ObjectInput.manifest()``, made when the DAG was built)
    to ``manifest`` (input.json); a changed input file changes it and reruns what follows."""
    return write_json(manifest, content)
