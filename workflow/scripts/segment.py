"""Rule segment: one mask per frame from the object's backend, masks.json, the QA sheet."""

from poseidon.core.snake import run_rule
from poseidon.segment.segment import run

run_rule(run, snakemake)  # noqa: F821
