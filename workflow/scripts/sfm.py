"""Rule sfm: COLMAP structure-from-motion of the preprocessed frames."""

import os
import sys

from poseidon.reconstruct.sfm import main

sys.stderr = open(snakemake.log[0], "w", buffering=1)  # noqa: F821
os.dup2(sys.stderr.fileno(), 2)  # COLMAP (C++) logs to file descriptor 2
sm = snakemake  # noqa: F821
conf = {**sm.params.conf, "num_threads": sm.threads}
main(conf, sm.input.images, sm.output.model, sm.output.report, sm.params.camera, sm.params.crop)
