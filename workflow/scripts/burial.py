"""Rule burial: seafloor plane, burial depth and its confidence."""

from poseidon.aggregate.burial import run
from poseidon.core.snake import run_rule

run_rule(run, snakemake)  # noqa: F821
