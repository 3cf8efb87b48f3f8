"""Rule sfm: COLMAP structure-from-motion of the preprocessed frames."""

from poseidon.core.snake import run_rule
from poseidon.reconstruct.sfm import run

run_rule(run, snakemake)  # noqa: F821
