"""Rule summary: the burial tables of all dives in one file."""

from poseidon.core.snake import run_rule
from poseidon.survey.summary import run

run_rule(run, snakemake)  # noqa: F821
