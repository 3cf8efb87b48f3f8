"""Rule qa: the object's QA pictures (frames.png, burial.png; paper Figures 10 and 11)."""

import sys

from poseidon.aggregate.refine_pose import cad_for
from poseidon.qa.qa import run_qa

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
keys = ("images", "masks", "hypotheses", "scale", "scaled", "pose", "burial")
files = {k: sm.input[k] for k in keys}
files["gt"] = sm.input.gt[0] if sm.input.gt else None
name = f"{sm.wildcards.dive}/{sm.wildcards.object}"
run_qa(
    files,
    cad_for(sm.params.cad),
    sm.output.frames,
    sm.output.burial,
    sm.params.conf,
    name,
)
print(f"wrote {sm.output.frames} and {sm.output.burial}", file=sys.stderr)
