# Monocular coarse pose (paper 3.8): FoundPose templates once per CAD model, shared by every
# object and dive that uses it, and H pose hypotheses per frame of each object.
wildcard_constraints:
    model=NAME,
    key="[0-9a-f]{12}",


rule templates:
    input:
        mesh=TEMPLATES.mesh,
    output:
        templates=directory(f"{TEMPLATES_DIR}/{{model}}/{{key}}"),
    log:
        f"{TEMPLATES_DIR}/{{model}}/logs/templates-{{key}}.log",
    benchmark:
        f"{TEMPLATES_DIR}/{{model}}/benchmarks/templates-{{key}}.tsv"
    # Runs first (every object's coarse_pose waits for it), on one thread: the renders and
    # features run on one (112 s alone at --cores 1, 119 s given 2 threads on the survey bench).
    priority: 10
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(8000),
        runtime=runtime(120),
    params:
        model="{model}",
        registry=config["cad_registry"],
        conf=config["templates"],
    script:
        "../scripts/templates.py"


rule coarse_pose:
    input:
        images=f"{RESULTS}/{{dive}}/{{object}}/undistorted/images",
        masks=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
        templates=TEMPLATES.folder,
    output:
        hypotheses=f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/coarse_pose.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/coarse_pose.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(2)
    resources:
        mem_mb=mem_mb(4000),
        runtime=runtime(20, per_frame=0.2),
    params:
        conf=config["coarse_pose"],
    script:
        "../scripts/coarse_pose.py"


OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json")
