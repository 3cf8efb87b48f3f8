"""Rule coarse_pose: H monocular pose hypotheses per frame from the model's templates."""

from poseidon.core.snake import run_rule
from poseidon.pose.coarse_pose import run

run_rule(run, snakemake)  # noqa: F821
