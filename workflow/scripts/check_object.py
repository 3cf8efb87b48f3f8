"""Rule check_object: one object's checked inputs (input.json)."""

from poseidon.core.snake import run_rule
from poseidon.inputs.check_object import run

run_rule(run, snakemake)  # noqa: F821
