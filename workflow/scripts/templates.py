"""Rule templates: render, describe and index the templates of one CAD model."""

import sys

from poseidon.pose.templates import build_templates, cad_model

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
cad = cad_model(sm.wildcards.model, sm.input.mesh, sm.params.registry)
out = build_templates(cad, sm.params.conf, sm.output.templates, log=sys.stderr)
print(f"templates of {cad.name} in {out}", file=sys.stderr)
