"""Rule evaluate: the object's poses and burial depth against its gt.json."""

import sys

from poseidon.aggregate.refine_pose import cad_for
from poseidon.evaluate.evaluate import run_evaluate

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
run_evaluate(
    sm.input.gt,
    sm.input.pose,
    sm.input.burial,
    sm.input.hypotheses,
    sm.input.cameras,
    cad_for(sm.params.cad),
    sm.output.metrics,
    sm.params.conf,
)
