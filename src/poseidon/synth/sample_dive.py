"""The sample_dive stage: the bundled synthetic sample dive, rendered from the CAD models."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from poseidon.synth.generate import generate_dive


def run(*, dive: Path, synth: Mapping) -> Path:
    """Render the dive ``synth`` (config ``sample_dive``) describes into ``dive``."""
    return generate_dive(
        Path(dive),
        seed=synth["seed"],
        n_objects=synth["objects"],
        difficulty=synth["difficulty"],
        n_frames=synth.get("frames"),
        width=synth["width"],
        height=synth["height"],
        models=synth.get("models"),
        lens=synth.get("lens", "rov"),
    )
