"""The backends behind one stage (segment, patch features, dense), picked by name.

Each backend is one class in a module of its own with a ``name`` and a ``default_conf`` holding
every option; the stage lists it as ``name -> "module:Class"`` (imported only when used). So a
new backend is one file plus its entry, and its options are checked from its declared defaults.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import ClassVar

from poseidon.core.config import conf_errors, merge_conf


class Backend:
    """What every backend shares: its name, its options and their check."""

    name: ClassVar[str] = ""
    stage: ClassVar[str] = ""
    default_conf: ClassVar[dict] = {}

    def __init__(self, conf: Mapping | None = None):
        self.conf = merge_conf(self.default_conf, conf, f"{self.stage}.{self.name}")
        self.info: dict = {}
        """What a run found worth recording (written to the stage's JSON)."""


class Backends:
    """The backends of ``stage`` by name (``entries``: name -> ``"module:Class"``)."""

    def __init__(self, stage: str, entries: Mapping[str, str]):
        self.stage = stage
        self.entries = dict(entries)

    def names(self) -> list[str]:
        return list(self.entries)

    def __contains__(self, name: object) -> bool:
        return name in self.entries

    def __iter__(self):
        return iter(self.entries)

    def get(self, name: str) -> type[Backend]:
        """The class of backend ``name``; ValueError naming the known ones otherwise."""
        if name not in self.entries:
            known = ", ".join(self.entries)
            raise ValueError(f"{self.stage}.backend: unknown backend {name!r} (known: {known})")
        module, cls = self.entries[name].split(":")
        return getattr(importlib.import_module(module), cls)

    def make(self, name: str, conf: Mapping | None = None) -> Backend:
        """Backend ``name`` configured by ``conf`` (its own block of the config)."""
        return self.get(name)(conf)

    def conf_errors(self, section: Mapping) -> list[str]:
        """What is wrong in a stage's config section with one block per backend: the chosen
        backend must be known, and every backend block must fit that backend's options."""
        errors = []
        chosen = section.get("backend")
        if chosen is not None and chosen != "auto" and chosen not in self.entries:
            errors.append(
                f"{self.stage}.backend: unknown backend {chosen!r} "
                f"(known: {', '.join(self.entries)})"
            )
        for name in self.entries:
            if isinstance(section.get(name), Mapping):
                cls = self.get(name)
                errors += conf_errors(cls.default_conf, section[name], f"{self.stage}.{name}")
        return errors
