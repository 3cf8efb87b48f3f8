# Segmented 3D reconstruction (paper 3.7): cameras and sparse model, the lens taken out of the
# frames, dense cloud, object/floor split.


rule sfm:
    input:
        images=f"{RESULTS}/{{dive}}/{{object}}/images",
    output:
        model=directory(f"{RESULTS}/{{dive}}/{{object}}/sfm"),
        report=f"{RESULTS}/{{dive}}/{{object}}/sfm.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/sfm.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/sfm.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(4)
    resources:
        mem_mb=mem_mb(4000),
        runtime=runtime(30, per_frame=0.4),
    params:
        conf=config["sfm"],
        camera=get_camera,
        crop=get_crop,
    script:
        "../scripts/sfm.py"


rule undistort:
    input:
        model=f"{RESULTS}/{{dive}}/{{object}}/sfm",
        report=f"{RESULTS}/{{dive}}/{{object}}/sfm.json",
        images=f"{RESULTS}/{{dive}}/{{object}}/images",
    output:
        undistorted=directory(f"{RESULTS}/{{dive}}/{{object}}/undistorted/images"),
        sparse=directory(f"{RESULTS}/{{dive}}/{{object}}/undistorted/sparse"),
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/undistort.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/undistort.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(2)
    resources:
        mem_mb=mem_mb(2000),
        runtime=runtime(10, per_frame=0.02),
    params:
        conf=config["undistort"],
    script:
        "../scripts/undistort.py"


rule dense:
    input:
        model=f"{RESULTS}/{{dive}}/{{object}}/undistorted/sparse",
        images=f"{RESULTS}/{{dive}}/{{object}}/undistorted/images",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
    output:
        cloud=f"{RESULTS}/{{dive}}/{{object}}/dense.ply",
        report=f"{RESULTS}/{{dive}}/{{object}}/dense.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/dense.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/dense.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(4)
    resources:
        mem_mb=mem_mb(6000),
        runtime=runtime(20, per_frame=0.2),
    params:
        conf=config["dense"],
    script:
        "../scripts/dense.py"


rule segment_cloud:
    input:
        cloud=f"{RESULTS}/{{dive}}/{{object}}/dense.ply",
        dense=f"{RESULTS}/{{dive}}/{{object}}/dense.json",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
        masks=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        masks_dir=f"{RESULTS}/{{dive}}/{{object}}/masks",
    output:
        object=f"{RESULTS}/{{dive}}/{{object}}/cloud_object.ply",
        floor=f"{RESULTS}/{{dive}}/{{object}}/cloud_floor.ply",
        report=f"{RESULTS}/{{dive}}/{{object}}/cloud_segmentation.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/segment_cloud.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/segment_cloud.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: object_threads(2)
    resources:
        mem_mb=mem_mb(3000),
        runtime=runtime(15, per_frame=0.05),
    params:
        conf=config["segment_cloud"],
    script:
        "../scripts/segment_cloud.py"


OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/cameras.json")
OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/dense.ply")
