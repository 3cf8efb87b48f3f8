# Segmentation (paper 3.6): one mask per frame from the object's backend, and the models'
# weights fetched on a connected machine (`snakemake --cores 1 fetch_models`).
from poseidon.inputs.models import configured_models


rule segment:
    input:
        unpack(SEGMENT.inputs),
    output:
        masks=directory(f"{RESULTS}/{{dive}}/{{object}}/masks"),
        report=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        qa=f"{RESULTS}/{{dive}}/{{object}}/qa/masks.png",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/segment.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/segment.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(4)
    resources:
        mem_mb=mem_mb(6000),
        runtime=runtime(20, per_frame=0.1),
    params:
        conf=SEGMENT.conf,
        prompt=SEGMENT.prompt,
        crop=get_crop,
    script:
        "../scripts/segment.py"


rule fetch_models:
    output:
        fetched=f"{config['segment']['grounded_sam']['models_dir']}/fetched.json",
    log:
        "logs/fetch_models.log",
    benchmark:
        "benchmarks/out/fetch_models.tsv"
    localrule: True
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(4000),
        runtime=runtime(60),
    params:
        models=configured_models(config),
    script:
        "../scripts/fetch_models.py"


OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/masks.json")
