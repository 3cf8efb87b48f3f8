"""Rule uncertainty: burial depth spread over random frame subsets."""

from poseidon.aggregate.uncertainty import run
from poseidon.core.snake import run_rule

run_rule(run, snakemake)  # noqa: F821
