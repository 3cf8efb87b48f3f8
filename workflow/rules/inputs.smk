# Checked inputs: the dive report and each object's resolved manifest.


rule check_dive:
    output:
        report=f"{RESULTS}/{{dive}}/input_report.json",
    log:
        f"{RESULTS}/{{dive}}/logs/check_dive.log",
    benchmark:
        f"{RESULTS}/{{dive}}/benchmarks/check_dive.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(500),
        runtime=runtime(5),
    params:
        content=get_dive_report,
    script:
        "../scripts/check_dive.py"


rule check_object:
    input:
        unpack(get_object_files),
    output:
        manifest=f"{RESULTS}/{{dive}}/{{object}}/input.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/check_object.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/check_object.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(500),
        runtime=runtime(5),
    params:
        content=get_object_manifest,
    script:
        "../scripts/check_object.py"
