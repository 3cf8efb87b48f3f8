"""Rule maps: burial_map.png and burial_map.html of one dive (paper Figure 14)."""

import sys

from poseidon.survey.maps import run_maps

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
pictures = dict(zip(sm.params.objects, sm.input.qa, strict=True))
run_maps(
    sm.input.table,
    sm.input.regions,
    pictures,
    sm.output.png,
    sm.output.html,
    sm.params.conf,
    sm.params.title,
)
print(f"wrote {sm.output.png} and {sm.output.html}", file=sys.stderr)
