"""Rule refine_pose: ICP and symmetry-aware averaging of the scale inliers."""

from poseidon.aggregate.refine_pose import run
from poseidon.core.snake import run_rule

run_rule(run, snakemake)  # noqa: F821
