"""Rule results_table: metrics.csv, the dive's Table 2 and the histograms of Figures 12-13."""

import sys

from poseidon.evaluate.results_table import run_results_table

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
metrics = dict(zip(sm.params.labelled, sm.input.metrics, strict=True))
outputs = {k: sm.output[k] for k in ("metrics", "table2", "table2_md", "hist", "hist2d")}
t2 = run_results_table(metrics, sm.input.table, outputs, sm.params.title)
print(t2.to_string(), file=sys.stderr)
