"""Rule summary: results/summary.csv, the burial tables of all dives."""

import sys

from poseidon.survey.dive_table import run_summary

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
summary = run_summary(sm.input.tables, sm.output.summary)
print(f"{len(summary)} objects in {len(sm.input.tables)} dive(s)", file=sys.stderr)
