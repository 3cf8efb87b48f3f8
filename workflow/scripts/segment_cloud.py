"""Rule segment_cloud: object and floor points of the dense cloud, by the masks."""

from poseidon.core.snake import run_rule
from poseidon.reconstruct.segment_cloud import run

run_rule(run, snakemake)  # noqa: F821
