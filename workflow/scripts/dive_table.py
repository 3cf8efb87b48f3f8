"""Rule dive_table: burial.csv, burial.gpkg and regions.csv of one dive."""

import sys

from poseidon.survey.dive_table import run_dive_table

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
oids = sm.params.objects
files = {
    oid: {k: sm.input[k][i] for k in ("burial", "masks", "hypotheses", "cameras")}
    for i, oid in enumerate(oids)
}
for oid, path in zip(oids, sm.input.uncertainty, strict=False):
    files[oid]["uncertainty"] = path
for oid, path in sm.params.labelled.items():
    files[oid]["gt"] = path
table = run_dive_table(
    sm.input.report, files, sm.output.table, sm.output.gpkg, sm.output.regions, sm.params.conf
)
print(
    f"{len(table)} objects, {(table['status'] == 'ok').sum()} with a burial depth", file=sys.stderr
)
