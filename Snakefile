# PoseIDON burial-mapping workflow: from ROV survey clips to the burial depth of every object.
from snakemake.utils import min_version, validate

min_version("9.0")


configfile: "config/config.yaml"


validate(config, "workflow/schemas/config.schema.yaml")


include: "workflow/rules/common.smk"
include: "workflow/rules/resources.smk"
include: "workflow/rules/inputs.smk"
include: "workflow/rules/frames.smk"
include: "workflow/rules/reconstruct.smk"
include: "workflow/rules/segment.smk"
include: "workflow/rules/synth.smk"
include: "workflow/rules/pose.smk"
include: "workflow/rules/aggregate.smk"
include: "workflow/rules/survey.smk"
include: "workflow/rules/export.smk"


rule all:
    default_target: True
    input:
        get_all_targets(),
