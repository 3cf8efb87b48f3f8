"""JSON-schema validation of user files, with messages that name the file and the key."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import jsonschema
import yaml

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "data" / "schemas"


@cache
def load_schema(name: str) -> dict:
    """The schema ``<name>.schema.yaml`` (package data; workflow/schemas links to it) as a dict."""
    path = SCHEMA_DIR / f"{name}.schema.yaml"
    with open(path) as fh:
        return yaml.safe_load(fh)


def _key_path(error: jsonschema.ValidationError) -> str:
    return ".".join(str(p) for p in error.absolute_path) or "(top level)"


def schema_errors(instance: object, name: str, where: str) -> list[str]:
    """Every violation of schema ``name`` by ``instance``, as ``"<where>: key 'k': ..."``.

    The schema's ``description`` of the offending key is appended as what was expected, so
    a user reads what the key is for next to what is wrong with it.
    """
    schema = load_schema(name)
    validator = jsonschema.Draft202012Validator(schema)
    messages = []
    for err in sorted(validator.iter_errors(instance), key=lambda e: list(e.absolute_path)):
        msg = f"{where}: key '{_key_path(err)}': {err.message}"
        desc = err.schema.get("description") if isinstance(err.schema, dict) else None
        if desc:
            msg += f" (expected: {desc})"
        messages.append(msg)
    return messages


def property_types(name: str) -> dict[str, str]:
    """Declared JSON type of each top-level property, used to coerce CSV cells."""
    props = load_schema(name).get("properties", {})
    return {k: v.get("type", "string") for k, v in props.items()}
