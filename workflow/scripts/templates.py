"""Rule templates: render, describe and index the templates of one CAD model."""

from poseidon.core.snake import run_rule
from poseidon.pose.templates import run

run_rule(run, snakemake)  # noqa: F821
