"""Rule scale: metric scale from the monocular hypotheses; scaled cameras and clouds."""

from poseidon.aggregate.scale import run
from poseidon.core.snake import run_rule

run_rule(run, snakemake)  # noqa: F821
