# The dive's poses for other tools: the BOP challenge format, so bop_toolkit's scripts can
# score a labelled dive (docs/CONTRACTS.md). Its input functions are in common.smk.


rule bop_export:
    input:
        unpack(get_bop_export_inputs),
    output:
        bop=directory(f"{RESULTS}/{{dive}}/bop"),
    log:
        f"{RESULTS}/{{dive}}/logs/bop_export.log",
    benchmark:
        f"{RESULTS}/{{dive}}/benchmarks/bop_export.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1500),
        runtime=runtime(15),
    params:
        objects=get_dive_objects,
        labelled=get_dive_labelled,
        cads=get_dive_cads,
        dive="{dive}",
        conf=config["export"]["bop"],
    script:
        "../scripts/bop_export.py"


if config["export"]["bop"]["enabled"]:
    DIVE_PRODUCTS.append(f"{RESULTS}/{{dive}}/bop")
