"""Rule qa: the object's QA pictures (paper Figures 10 and 11)."""

from poseidon.core.snake import run_rule
from poseidon.qa.qa import run

run_rule(run, snakemake)  # noqa: F821
