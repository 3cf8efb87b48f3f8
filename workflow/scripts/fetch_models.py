"""Rule fetch_models: the foundation models' weights, on a connected machine."""

from poseidon.core.snake import run_rule
from poseidon.inputs.fetch_models import run

run_rule(run, snakemake)  # noqa: F821
