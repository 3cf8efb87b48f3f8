"""Rule frames: sample the clip, drop blurred frames, geotag."""

from poseidon.core.snake import run_rule
from poseidon.reconstruct.frames import run

run_rule(run, snakemake)  # noqa: F821
