"""Rule dense: dense point cloud of the undistorted model."""

from poseidon.core.snake import run_rule
from poseidon.reconstruct.dense import run

run_rule(run, snakemake)  # noqa: F821
