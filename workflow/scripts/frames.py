"""Rule frames: sample the clip or copy the frames, skip blurred ones, geotag."""

import sys

from poseidon.core.io import read_json, write_json
from poseidon.reconstruct.frames import extract_frames

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
report = extract_frames(read_json(sm.input.manifest), sm.output.images, sm.params.conf)
print(
    f"kept {report['n_kept']} of {report['n_read']} frames, {report['n_blurred']} blurred",
    file=sys.stderr,
)
write_json(sm.output.report, report)
