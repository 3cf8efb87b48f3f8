"""Patch-feature backends of the templates and coarse_pose stages, picked by name.

One file per backend (hloc's extractors/): ``dinov2`` (the paper's, through transformers) and
``silhouette`` (offline, no weights). A new backend is a new module here and a line in
``BACKENDS``.
"""

from __future__ import annotations

from collections.abc import Mapping

from poseidon.core.registry import Backends
from poseidon.pose.features.base import PATCH_SIZE, FeatureExtractor

BACKENDS = Backends(
    "templates",
    {
        "dinov2": "poseidon.pose.features.dinov2:Dinov2",
        "silhouette": "poseidon.pose.features.silhouette:Silhouette",
    },
)
"""Backend name -> ``module:class``; modules are imported only when their backend is used."""


def load_extractor(name: str, conf: Mapping | None = None) -> FeatureExtractor:
    """Backend ``name`` configured by ``conf`` (its own options; see its ``default_conf``)."""
    return BACKENDS.make(name, conf)


__all__ = ["BACKENDS", "PATCH_SIZE", "FeatureExtractor", "load_extractor"]
