"""Rule preprocess: crop and inpaint the overlay of every frame."""

import sys

import cv2

from poseidon.core.io import write_json
from poseidon.reconstruct.preprocess import preprocess_images

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
overlay = sm.input.overlay[0] if sm.input.overlay else None
report, mask = preprocess_images(
    sm.input.images, sm.output.images, overlay, sm.params.crop, sm.params.conf
)
cv2.imwrite(sm.output.overlay, mask.astype("uint8") * 255)
write_json(sm.output.report, report)
