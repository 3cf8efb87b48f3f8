"""Rule preprocess: crop and Telea-inpaint the burned-in overlay."""

from poseidon.core.snake import run_rule
from poseidon.reconstruct.preprocess import run

run_rule(run, snakemake)  # noqa: F821
