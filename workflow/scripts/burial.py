"""Rule burial: seafloor plane around the object and burial depth."""

import sys

from poseidon.aggregate.burial import run_burial
from poseidon.aggregate.refine_pose import cad_for

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
result = run_burial(
    sm.input.pose,
    sm.input.scaled,
    sm.input.cameras,
    sm.input.scale,
    cad_for(sm.params.cad),
    sm.output.burial,
    sm.params.conf,
)
print(f"status {result['status']}, depth {result.get('burial_depth_m')}", file=sys.stderr)
