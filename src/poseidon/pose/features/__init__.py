"""Patch-feature backends of the templates and coarse_pose stages, picked by name.

One file per backend (hloc's extractors/): ``dinov2`` (the paper's, through transformers) and
``silhouette`` (offline, no weights). A new backend is a new module here and a line in
``BACKENDS``.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping

from poseidon.pose.features.base import PATCH_SIZE, FeatureExtractor

BACKENDS = {
    "dinov2": "poseidon.pose.features.dinov2:Dinov2",
    "silhouette": "poseidon.pose.features.silhouette:Silhouette",
}
"""Backend name -> ``module:class``; modules are imported only when their backend is used."""


def backend_class(name: str) -> type[FeatureExtractor]:
    """The class of backend ``name``; ValueError listing the known names."""
    if name not in BACKENDS:
        raise ValueError(f"unknown feature backend '{name}' (known: {', '.join(BACKENDS)})")
    module, cls = BACKENDS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def load_extractor(name: str, conf: Mapping | None = None) -> FeatureExtractor:
    """Backend ``name`` configured by ``conf`` (its own options; see its ``default_conf``)."""
    return backend_class(name)(conf)


__all__ = ["BACKENDS", "PATCH_SIZE", "FeatureExtractor", "backend_class", "load_extractor"]
