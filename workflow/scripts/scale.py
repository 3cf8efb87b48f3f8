"""Rule scale: metric scale from the monocular hypotheses; scaled cameras and clouds."""

import sys

from poseidon.aggregate.refine_pose import run_scale

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
clouds = {"cloud_object": sm.input.cloud_object, "cloud_floor": sm.input.cloud_floor}
result = run_scale(
    sm.input.hypotheses,
    sm.input.cameras,
    clouds,
    sm.output.scale,
    sm.output.scaled,
    sm.params.conf,
    sm.input.segmentation,
)
print(f"status {result['status']}, s = {result['s']}", file=sys.stderr)
