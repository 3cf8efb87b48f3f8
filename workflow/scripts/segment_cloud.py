"""Rule segment_cloud: object and floor points of the dense cloud, by the masks."""

import sys

from poseidon.core.io import read_json
from poseidon.reconstruct.segment_cloud import main

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
conf = {**sm.params.conf, "num_threads": sm.threads}
report = main(
    conf,
    sm.input.cloud,
    sm.input.dense,
    sm.input.cameras,
    sm.input.masks,
    sm.input.masks_dir,
    sm.output.object,
    sm.output.floor,
    sm.output.report,
)
print(read_json(report), file=sys.stderr)
