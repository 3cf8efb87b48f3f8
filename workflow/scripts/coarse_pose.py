"""Rule coarse_pose: H monocular pose hypotheses per frame from the model's templates."""

import sys

from poseidon.core.io import write_json
from poseidon.pose.coarse_pose import main
from poseidon.pose.templates import load_templates

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
tset = load_templates(sm.input.templates)
result = main(sm.params.conf, sm.input.images, sm.input.masks, sm.input.cameras, tset)
write_json(sm.output.hypotheses, result)
print(
    f"{len(result['frames'])} frames, {len(result['missing'])} missing, "
    f"{result['seconds_per_frame']} s per frame ({result['backend']})",
    file=sys.stderr,
)
