"""Render the synthetic sample dive described by ``config['sample_dive']``."""

import sys
from pathlib import Path

from poseidon.synth import generate_dive

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
p = snakemake.params.synth  # noqa: F821
generate_dive(
    Path(snakemake.output[0]),  # noqa: F821
    seed=p["seed"],
    n_objects=p["objects"],
    difficulty=p["difficulty"],
    n_frames=p.get("frames"),
    width=p["width"],
    height=p["height"],
    models=p.get("models"),
    lens=p.get("lens", "rov"),
)
