"""Rule evaluate: the object's poses and burial depth scored against its labels."""

from poseidon.core.snake import run_rule
from poseidon.evaluate.evaluate import run

run_rule(run, snakemake)  # noqa: F821
