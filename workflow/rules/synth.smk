# The synthetic sample dive (rendered from the CAD models, with exact ground truth).


rule sample_dive:
    output:
        dive=directory(config["sample_dive"]["out"]),
    log:
        "logs/sample_dive.log",
    benchmark:
        "benchmarks/out/sample_dive.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(2000),
        runtime=runtime(30),
    params:
        synth=config["sample_dive"],
    script:
        "../scripts/sample_dive.py"
