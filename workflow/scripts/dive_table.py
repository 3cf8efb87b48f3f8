"""Rule dive_table: the dive's geolocated burial table and regions."""

from poseidon.core.snake import run_rule
from poseidon.survey.dive_table import run

run_rule(run, snakemake)  # noqa: F821
