"""Rule segment: one mask per frame from the object's backend, masks.json, the QA picture."""

import sys

from poseidon.core.io import read_json
from poseidon.segment.segment import SegmentInputs, main
from poseidon.segment.sheet import masks_sheet

sys.stderr = open(snakemake.log[0], "w")  # noqa: F821
sm = snakemake  # noqa: F821
inputs = SegmentInputs.from_files(
    sm.input.images,
    prompt=sm.params.prompt,
    masks=sm.input.get("masks", []),
    crop=sm.params.crop,
    cameras=sm.input.get("cameras"),
    dense=sm.input.get("dense"),
    dense_report=sm.input.get("dense_report"),
)
report = main(sm.params.conf, inputs, sm.output.masks, sm.output.report)
masks_sheet(inputs.images, read_json(report), sm.output.masks, sm.output.qa)
