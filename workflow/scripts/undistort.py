"""Rule undistort: the lens sfm found taken out of the frames and the model, once."""

import sys

from poseidon.reconstruct.undistort import run

sys.stderr = open(snakemake.log[0], "w", buffering=1)  # noqa: F821
sm = snakemake  # noqa: F821
conf = {**sm.params.conf, "num_threads": sm.threads}
run(
    sm.input.model,
    sm.input.report,
    sm.input.images,
    sm.output.images,
    sm.output.model,
    sm.output.cameras,
    conf,
)
