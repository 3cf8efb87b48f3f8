"""Rule uncertainty: burial depth over random subsets of the object's frames."""

import sys

from poseidon.aggregate.refine_pose import cad_for
from poseidon.aggregate.uncertainty import run_uncertainty

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
clouds = {"cloud_object": sm.input.cloud_object, "cloud_floor": sm.input.cloud_floor}
result = run_uncertainty(
    sm.input.hypotheses,
    sm.input.cameras,
    clouds,
    cad_for(sm.params.cad),
    sm.output.uncertainty,
    sm.params.conf,
    sm.params.stages,
)
print(
    f"status {result['status']}, {result['n_ok']} of {result['n_subsets']} subsets, "
    f"burial depth std {result['burial_depth_std_m']}",
    file=sys.stderr,
)
