"""Rule dense: dense point cloud of the sfm model (backend from the config)."""

import os
import sys

from poseidon.reconstruct.dense import main
from poseidon.reconstruct.segment_cloud import read_ply

sys.stderr = open(snakemake.log[0], "w", buffering=1)  # noqa: F821
os.dup2(sys.stderr.fileno(), 2)  # COLMAP (C++) logs to file descriptor 2
sm = snakemake  # noqa: F821
conf = {**sm.params.conf, "num_threads": sm.threads}
main(conf, sm.input.model, sm.input.images, sm.input.cameras, sm.output.cloud, sm.output.report)
print(f"{sm.output.cloud}: {len(read_ply(sm.output.cloud))} points", file=sys.stderr)
