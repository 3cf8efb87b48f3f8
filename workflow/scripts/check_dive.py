"""Rule check_dive: the dive's checked settings and objects (input_report.json)."""

from poseidon.core.snake import run_rule
from poseidon.inputs.check_dive import run

run_rule(run, snakemake)  # noqa: F821
