# What a dive gives its scientist (paper section 5): QA pictures per object, the burial table,
# regions and rates, maps, scores against labels, and the summary across dives.
# Needs aggregate.smk (get_cad, get_cad_mesh) included before it.


rule qa:
    input:
        images=f"{RESULTS}/{{dive}}/{{object}}/undistorted/images",
        masks=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        hypotheses=f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json",
        scale=f"{RESULTS}/{{dive}}/{{object}}/scale.json",
        scaled=f"{RESULTS}/{{dive}}/{{object}}/scaled",
        pose=f"{RESULTS}/{{dive}}/{{object}}/pose.json",
        burial=f"{RESULTS}/{{dive}}/{{object}}/burial.json",
        mesh=get_cad_mesh,
        gt=get_labels,
    output:
        frames_picture=report(
            f"{RESULTS}/{{dive}}/{{object}}/qa/frames.png",
            caption="../report/qa_frames.rst",
            category="QA pictures",
            subcategory="{dive}",
            labels={"object": "{object}", "picture": "frames"},
        ),
        burial_picture=report(
            f"{RESULTS}/{{dive}}/{{object}}/qa/burial.png",
            caption="../report/qa_burial.rst",
            category="QA pictures",
            subcategory="{dive}",
            labels={"object": "{object}", "picture": "burial"},
        ),
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/qa.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/qa.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1500),
        runtime=runtime(10),
    params:
        conf=config["survey"]["qa"],
        cad=get_cad,
        name="{dive}/{object}",
    script:
        "../scripts/qa.py"


rule scene:
    input:
        burial=f"{RESULTS}/{{dive}}/{{object}}/burial.json",
        scaled=f"{RESULTS}/{{dive}}/{{object}}/scaled",
        mesh=get_cad_mesh,
    output:
        scene=report(
            f"{RESULTS}/{{dive}}/{{object}}/scene.glb",
            caption="../report/scene.rst",
            category="3D scenes",
            subcategory="{dive}",
            labels={"object": "{object}", "file": "scene.glb"},
        ),
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/scene.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/scene.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1500),
        runtime=runtime(10),
    params:
        cad=get_cad,
        half_m=config["burial"]["floor_radius_m"],
    script:
        "../scripts/scene.py"


rule uncertainty:
    input:
        hypotheses=f"{RESULTS}/{{dive}}/{{object}}/hypotheses.json",
        cameras=f"{RESULTS}/{{dive}}/{{object}}/cameras.json",
        cloud_object=f"{RESULTS}/{{dive}}/{{object}}/cloud_object.ply",
        cloud_floor=f"{RESULTS}/{{dive}}/{{object}}/cloud_floor.ply",
        masks=f"{RESULTS}/{{dive}}/{{object}}/masks.json",
        masks_dir=f"{RESULTS}/{{dive}}/{{object}}/masks",
        mesh=get_cad_mesh,
    output:
        uncertainty=f"{RESULTS}/{{dive}}/{{object}}/uncertainty.json",
    log:
        f"{RESULTS}/{{dive}}/{{object}}/logs/uncertainty.log",
    benchmark:
        f"{RESULTS}/{{dive}}/{{object}}/benchmarks/uncertainty.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(2500),
        runtime=runtime(30, per_frame=0.1),
    params:
        conf=config["uncertainty"],
        stages=get_stage_confs,
        cad=get_cad,
    script:
        "../scripts/uncertainty.py"


rule dive_table:
    input:
        unpack(get_dive_table_inputs),
    output:
        table=report(
            f"{RESULTS}/{{dive}}/burial.csv",
            caption="../report/burial_table.rst",
            category="Burial",
            subcategory="{dive}",
            labels={"file": "burial.csv"},
        ),
        gpkg=f"{RESULTS}/{{dive}}/burial.gpkg",
        regions=report(
            f"{RESULTS}/{{dive}}/regions.csv",
            caption="../report/regions.rst",
            category="Burial",
            subcategory="{dive}",
            labels={"file": "regions.csv"},
        ),
    log:
        f"{RESULTS}/{{dive}}/logs/dive_table.log",
    benchmark:
        f"{RESULTS}/{{dive}}/benchmarks/dive_table.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1000),
        runtime=runtime(10),
    params:
        objects=get_dive_objects,
        labelled=get_dive_labelled,
        conf=get_region_conf,
    script:
        "../scripts/dive_table.py"


rule maps:
    input:
        table=f"{RESULTS}/{{dive}}/burial.csv",
        regions=f"{RESULTS}/{{dive}}/regions.csv",
        qa=get_dive_qa,
    output:
        png=report(
            f"{RESULTS}/{{dive}}/burial_map.png",
            caption="../report/burial_map.rst",
            category="Burial",
            subcategory="{dive}",
            labels={"file": "burial_map.png"},
        ),
        html=report(
            f"{RESULTS}/{{dive}}/burial_map.html",
            caption="../report/burial_map_html.rst",
            category="Burial",
            subcategory="{dive}",
            labels={"file": "burial_map.html"},
        ),
    log:
        f"{RESULTS}/{{dive}}/logs/maps.log",
    benchmark:
        f"{RESULTS}/{{dive}}/benchmarks/maps.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1500),
        runtime=runtime(15),
    params:
        objects=get_dive_objects,
        # linked from the popups, not read: a rewritten scene does not redraw the map
        scenes=get_dive_scenes,
        conf=get_map_conf,
        title=get_dive_title,
    script:
        "../scripts/maps.py"


rule results_table:
    input:
        object_metrics=get_dive_metrics,
        table=f"{RESULTS}/{{dive}}/burial.csv",
    output:
        metrics=report(
            f"{RESULTS}/{{dive}}/metrics.csv",
            caption="../report/metrics.rst",
            category="Scores against labels",
            subcategory="{dive}",
            labels={"file": "metrics.csv"},
        ),
        table2=report(
            f"{RESULTS}/{{dive}}/table2.csv",
            caption="../report/table2.rst",
            category="Scores against labels",
            subcategory="{dive}",
            labels={"file": "table2.csv"},
        ),
        table2_md=f"{RESULTS}/{{dive}}/table2.md",
        hist=report(
            f"{RESULTS}/{{dive}}/burial_hist.png",
            caption="../report/burial_hist.rst",
            category="Scores against labels",
            subcategory="{dive}",
            labels={"file": "burial_hist.png"},
        ),
        hist2d=report(
            f"{RESULTS}/{{dive}}/burial_hist2d.png",
            caption="../report/burial_hist2d.rst",
            category="Scores against labels",
            subcategory="{dive}",
            labels={"file": "burial_hist2d.png"},
        ),
    log:
        f"{RESULTS}/{{dive}}/logs/results_table.log",
    benchmark:
        f"{RESULTS}/{{dive}}/benchmarks/results_table.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1000),
        runtime=runtime(10),
    params:
        labelled=get_dive_labelled,
        title=get_dive_title,
    script:
        "../scripts/results_table.py"


rule summary:
    input:
        tables=dive_targets(f"{RESULTS}/{{dive}}/burial.csv"),
    output:
        summary=report(
            f"{RESULTS}/summary.csv",
            caption="../report/summary.rst",
            category="Burial",
            subcategory="all dives",
            labels={"file": "summary.csv"},
        ),
    log:
        f"{RESULTS}/logs/summary.log",
    benchmark:
        f"{RESULTS}/benchmarks/summary.tsv"
    conda:
        "../envs/poseidon.yaml"
    threads: 1
    resources:
        mem_mb=mem_mb(1000),
        runtime=runtime(10),
    script:
        "../scripts/summary.py"


OBJECT_PRODUCTS.extend(
    f"{RESULTS}/{{dive}}/{{object}}/qa/{name}.png" for name in ("frames", "burial")
)
OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/scene.glb")
if config["uncertainty"]["enabled"]:
    OBJECT_PRODUCTS.append(f"{RESULTS}/{{dive}}/{{object}}/uncertainty.json")
DIVE_PRODUCTS.extend(
    f"{RESULTS}/{{dive}}/{name}"
    for name in ("burial.csv", "burial.gpkg", "regions.csv")
    + ("burial_map.png", "burial_map.html")
)
LABELLED_DIVE_PRODUCTS.extend(
    f"{RESULTS}/{{dive}}/{name}"
    for name in ("metrics.csv", "table2.csv", "table2.md")
    + ("burial_hist.png", "burial_hist2d.png")
)
SURVEY_PRODUCTS.append(f"{RESULTS}/summary.csv")
