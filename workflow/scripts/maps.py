"""Rule maps: the dive's burial maps (PNG and HTML)."""

from poseidon.core.snake import run_rule
from poseidon.survey.maps import run

run_rule(run, snakemake)  # noqa: F821
