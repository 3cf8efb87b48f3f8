"""Rule sample_dive: render the synthetic sample dive."""

from poseidon.core.snake import run_rule
from poseidon.synth.sample_dive import run

run_rule(run, snakemake)  # noqa: F821
