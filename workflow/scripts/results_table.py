"""Rule results_table: metrics.csv, the paper's Table 2 and its histograms."""

from poseidon.core.snake import run_rule
from poseidon.evaluate.results_table import run

run_rule(run, snakemake)  # noqa: F821
