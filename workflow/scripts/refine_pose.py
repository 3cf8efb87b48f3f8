"""Rule refine_pose: ICP of the scale inliers, symmetry-aware rotation averaging."""

import sys

from poseidon.aggregate.refine_pose import cad_for, run_refine

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
result = run_refine(
    sm.input.hypotheses,
    sm.input.scale,
    sm.input.scaled,
    cad_for(sm.params.cad),
    sm.output.pose,
    sm.params.conf,
)
print(f"status {result['status']}", file=sys.stderr)
