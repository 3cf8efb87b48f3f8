"""Rule bop_export: the dive's poses, models and labels in the BOP challenge format."""

from poseidon.core.snake import run_rule
from poseidon.evaluate.bop_export import run

run_rule(run, snakemake)  # noqa: F821
