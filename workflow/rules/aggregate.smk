# Multiview aggregation and burial (paper 3.9-3.10), and scoring against labels (section 4).


rule scale:
    input:
        hypotheses=f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
        cloud_object=f"{RESULTS}/{{dive}}/{{object}}/cloud_object.ply",
        cloud_floor=f"{RESULTS}/{{dive}}/{{object}}/cloud_floor.ply",
        segmentation=f"{RESULTS}/{{dive}}/{{object}}/cloud_segmentation.json",
    output:
        scale=f"{RESULTS}/{{dive}}/{{object}}/scale.json",
        scaled=directory(f"{RESULTS}/{{dive}}/{{object}}/scaled"),
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/scale.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/scale.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1000),
        runtime=runtime(10),
    params:
        conf=config["scale"],
    script:
        "../scripts/scale.py"


rule refine_pose:
    input:
        hypotheses=f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json",
        scale=f"{RESULTS}/{{dive}}/{{object}}/scale.json",
        scaled=f"{RESULTS}/{{dive}}/{{object}}/scaled",
        masks=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        masks_dir=f"{RESULTS}/{{dive}}/{{object}}/masks",
        mesh=get_cad_mesh,
    output:
        pose=f"{RESULTS}/{{dive}}/{{object}}/pose.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/refine_pose.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/refine_pose.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1500),
        runtime=runtime(15, per_frame=0.05),
    params:
        conf=config["refine_pose"],
        cad=get_cad,
    script:
        "../scripts/refine_pose.py"


rule burial:
    input:
        pose=f"{RESULTS}/{{dive}}/{{object}}/pose.json",
        scale=f"{RESULTS}/{{dive}}/{{object}}/scale.json",
        scaled=f"{RESULTS}/{{dive}}/{{object}}/scaled",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
        masks=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        masks_dir=f"{RESULTS}/{{dive}}/{{object}}/masks",
        mesh=get_cad_mesh,
    output:
        burial=f"{RESULTS}/{{dive}}/{{object}}/burial.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/burial.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/burial.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(2500),
        runtime=runtime(10),
    params:
        conf=config["burial"],
        cad=get_cad,
    script:
        "../scripts/burial.py"


rule evaluate:
    input:
        gt=get_gt,
        pose=f"{RESULTS}/{{dive}}/{{object}}/pose.json",
        burial=f"{RESULTS}/{{dive}}/{{object}}/burial.json",
        hypotheses=f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
        mesh=get_cad_mesh,
    output:
        metrics=f"{RESULTS}/{{dive}}/{{object}}/metrics.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/evaluate.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/evaluate.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1500),
        runtime=runtime(30, per_frame=0.05),
    params:
        conf=config["evaluate"],
        cad=get_cad,
    script:
        "../scripts/evaluate.py"


OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/burial.json")
LABELLED_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/metrics.json")
