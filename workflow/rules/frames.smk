# Frames and preprocessing: from a clip to the inpainted images the stages read.


rule frames:
    input:
        unpack(get_object_files),
        manifest=f"{RESULTS}/{{dive}}/{{object}}/input.json",
    output:
        images=directory(f"{RESULTS}/{{dive}}/{{object}}/images_raw"),
        report=f"{RESULTS}/{{dive}}/{{object}}/frames.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/frames.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/frames.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1000),
        runtime=runtime(30),
    params:
        conf=get_frames_conf,
    script:
        "../scripts/frames.py"


rule preprocess:
    input:
        raw=f"{RESULTS}/{{dive}}/{{object}}/images_raw",
        dive_overlay=get_overlay_mask,
    output:
        images=directory(f"{RESULTS}/{{dive}}/{{object}}/images"),
        report=f"{RESULTS}/{{dive}}/{{object}}/preprocess.json",
        overlay=f"{RESULTS}/{{dive}}/{{object}}/overlay_mask.png",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/preprocess.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/preprocess.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(2)
    resources:
        mem_mb=mem_mb(1000),
        runtime=runtime(10, per_frame=0.02),
    params:
        crop=get_crop,
        conf=config["preprocess"],
    script:
        "../scripts/preprocess.py"


OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/preprocess.json")
