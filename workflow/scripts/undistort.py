"""Rule undistort: the lens sfm found taken out of the frames and the model."""

from poseidon.core.snake import run_rule
from poseidon.reconstruct.undistort import run

run_rule(run, snakemake)  # noqa: F821
