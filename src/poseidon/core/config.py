"""Stage settings: a stage's or backend's ``default_conf`` with the user's values merged over it.

Every stage and every backend declares all of its options with their defaults; a key it does
not know is an error naming the section and the known keys, so a misspelt setting in a survey's
config never goes unnoticed, and a value of the wrong type is refused the same way.
"""

from __future__ import annotations

from collections.abc import Mapping


def deep_merge(base: Mapping, update: Mapping) -> dict:
    """``base`` with ``update`` merged in, mappings key by key (neither is changed)."""
    out = dict(base)
    for key, value in update.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _type_error(default, value) -> str | None:
    """Why ``value`` cannot stand for an option whose default is ``default``, or None."""
    if default is None or value is None:
        return None
    if isinstance(default, bool) or isinstance(value, bool):
        ok = isinstance(default, bool) and isinstance(value, bool)
    elif isinstance(default, int | float):
        ok = isinstance(value, int | float) and (
            isinstance(default, float) or isinstance(value, int)
        )
    elif isinstance(default, str):
        ok = isinstance(value, str)
    elif isinstance(default, list | tuple):
        ok = isinstance(value, list | tuple)
    elif isinstance(default, Mapping):
        ok = isinstance(value, Mapping)
    else:
        ok = True
    return None if ok else f"expected {type(default).__name__}, got {value!r}"


def conf_errors(default_conf: Mapping, conf: Mapping | None, where: str) -> list[str]:
    """Unknown keys and values of the wrong type in ``conf``, each naming ``where.key``."""
    errors = []
    for key, value in (conf or {}).items():
        if key not in default_conf:
            known = ", ".join(sorted(default_conf)) or "none"
            errors.append(f"{where}: unknown setting '{key}' (known: {known})")
            continue
        why = _type_error(default_conf[key], value)
        if why:
            errors.append(f"{where}.{key}: {why}")
    return errors


def merge_conf(default_conf: Mapping, conf: Mapping | None, where: str) -> dict:
    """``conf`` merged over ``default_conf``; ValueError listing every unknown or mistyped key."""
    errors = conf_errors(default_conf, conf, where)
    if errors:
        raise ValueError("\n".join(errors))
    return deep_merge(default_conf, conf or {})
