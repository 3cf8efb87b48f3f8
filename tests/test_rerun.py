"""Snakemake-level runs of the survey rules: a real run over hand-made stage files, the report,
and which jobs a changed plane threshold schedules (burial and what follows, nothing before).

The survey rules run now through a small Snakefile that includes common, resources, inputs,
aggregate and survey; the stage files upstream of ``scale`` are made by
``survey_scene.object_results``. The last test dry-runs the repository's own Snakefile and waits
for the full DAG.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import geopandas as gpd
import pandas as pd
import pytest
import yaml

from conftest import REPO
from survey_scene import object_results

SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
RULES = REPO / "workflow" / "rules"
BURIAL_AND_AFTER = {
    *("burial", "evaluate", "qa", "scene", "dive_table", "maps", "results_table", "summary"),
    "bop_export",
}
BEFORE_BURIAL = {
    "scale",
    "refine_pose",
    "sfm",
    "undistort",
    "dense",
    "segment",
    "segment_cloud",
    "templates",
    "coarse_pose",
    "frames",
    "preprocess",
    "check_object",
}
SURVEY_SNAKEFILE = f"""
from snakemake.utils import validate

configfile: "config/config.yaml"

validate(config, "{REPO}/workflow/schemas/config.schema.yaml")

include: "{RULES}/common.smk"
include: "{RULES}/resources.smk"
include: "{RULES}/inputs.smk"
include: "{RULES}/aggregate.smk"
include: "{RULES}/survey.smk"

rule all:
    default_target: True
    input:
        get_all_targets(),
"""


def write_config(path: Path, dive: Path, results: Path, **overrides) -> Path:
    conf = {"dives": [str(dive)], "results_dir": str(results), **overrides}
    path.write_text(yaml.safe_dump(conf))
    return path


def snakemake(*args, snakefile: Path | None = None, timeout=300) -> subprocess.CompletedProcess:
    cmd = [SNAKEMAKE, "--nolock", *(["--snakefile", str(snakefile)] if snakefile else []), *args]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=timeout)


def scheduled(proc: subprocess.CompletedProcess) -> dict[str, int]:
    """Job counts per rule from a dry run's summary table."""
    counts = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"^(\w+)\s+(\d+)$", line.strip())
        if m and m.group(1) != "total":
            counts[m.group(1)] = int(m.group(2))
    return counts


def survey_dive(tmp_path: Path) -> tuple[Path, Path]:
    """A dive of two objects 60 m apart: a labelled barrel, with the stage files upstream of
    ``scale`` made for it, and a mousetrap the input checks refuse (it has no clip)."""
    dive, results = tmp_path / "dive", tmp_path / "results"
    settings = {"name": "d1", "date": "2021-03-20", "dump_years": [1947, 1961]}
    (dive / "barrel_01" / "frames").mkdir(parents=True)
    (dive / "mousetrap_03").mkdir()
    (dive / "dive.yaml").write_text(yaml.safe_dump(settings))
    (dive / "objects.csv").write_text(
        "object_id,cad_model,lat,lon,depth_m,notes\n"
        "barrel_01,barrel,33.6140,-118.4250,890,\n"
        "mousetrap_03,mousetrap,33.6144,-118.4247,880,no clip\n"
    )
    folder = results / "d1" / "barrel_01"
    object_results(folder, depth=0.25, n_frames=5, size=(160, 120))
    for img in sorted((folder / "undistorted" / "images").iterdir()):
        cv2.imwrite(str(dive / "barrel_01" / "frames" / img.name), cv2.imread(str(img)))
    shutil.move(folder / "gt.json", dive / "barrel_01" / "gt.json")
    # scale and what follows are the workflow's to make
    for name in ("scale.json", "pose.json", "burial.json"):
        (folder / name).unlink()
    shutil.rmtree(folder / "scaled")
    return dive, results


@pytest.fixture(scope="module")
def survey(tmp_path_factory) -> dict:
    """The survey rules run for real over a hand-made dive."""
    tmp = tmp_path_factory.mktemp("survey")
    dive, results = survey_dive(tmp)
    snakefile = tmp / "Snakefile"
    snakefile.write_text(SURVEY_SNAKEFILE)
    fast = {"evaluate": {"vsd": False}, "refine_pose": {"icp_samples": 500, "icp_rounds": 2}}
    config = write_config(tmp / "survey.yaml", dive, results, **fast)
    proc = snakemake("--cores", "2", "--configfile", str(config), snakefile=snakefile)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return {
        "tmp": tmp,
        "dive": dive,
        "results": results,
        "snakefile": snakefile,
        "config": config,
        "fast": fast,
    }


def test_survey_rules_make_every_product(survey):
    d = survey["results"] / "d1"
    for name in (
        "burial.csv",
        "burial.gpkg",
        "regions.csv",
        "burial_map.png",
        "burial_map.html",
        "metrics.csv",
        "table2.csv",
        "table2.md",
        "burial_hist.png",
        "burial_hist2d.png",
    ):
        assert (d / name).stat().st_size > 0, name
    for name in ("frames.png", "burial.png"):
        assert cv2.imread(str(d / "barrel_01" / "qa" / name)) is not None
    table = pd.read_csv(d / "burial.csv")
    assert table["object_id"].tolist() == ["barrel_01", "mousetrap_03"]
    assert table["status"][0] == "ok" and table["region"].tolist() == ["R1", "R1"]
    assert table["status"][1].startswith("input: ") and "no frames/" in table["status"][1]
    assert table["burial_depth_m"][0] == pytest.approx(0.25, abs=0.02)
    assert table["labelled_burial_depth_m"][0] == 0.25
    assert gpd.read_file(d / "burial.gpkg").crs.to_epsg() == 4326
    assert pd.read_csv(d / "metrics.csv")["object_id"].tolist() == ["barrel_01"]
    summary = pd.read_csv(survey["results"] / "summary.csv")
    assert summary["object_id"].tolist() == table["object_id"].tolist()


def test_report_gathers_tables_maps_and_pictures(survey):
    out = survey["tmp"] / "report.html"
    args = ("--report", str(out), "--configfile", str(survey["config"]))
    proc = snakemake(*args, snakefile=survey["snakefile"])
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = out.read_text(errors="replace")
    for name in (
        "burial.csv",
        "regions.csv",
        "burial_map.png",
        "burial_map.html",
        "table2.csv",
        "burial_hist2d.png",
        "summary.csv",
        "frames.png",
        "burial.png",
    ):
        assert name in text, name


def test_plane_threshold_reruns_burial_and_what_follows(survey):
    args = ("-n", "--configfile")
    same = snakemake(*args, str(survey["config"]), snakefile=survey["snakefile"])
    assert scheduled(same) == {}
    changed = write_config(
        survey["tmp"] / "changed.yaml",
        survey["dive"],
        survey["results"],
        burial={"plane_threshold_m": 0.03},
        **survey["fast"],
    )
    counts = scheduled(snakemake(*args, str(changed), snakefile=survey["snakefile"]))
    assert counts == {
        "burial": 1,
        "evaluate": 1,
        "qa": 1,
        "scene": 1,
        "dive_table": 1,
        "maps": 1,
        "results_table": 1,
        "summary": 1,
        "all": 1,
    }
    colours = write_config(
        survey["tmp"] / "colours.yaml",
        survey["dive"],
        survey["results"],
        survey={"map": {"colormap": "magma"}},
        **survey["fast"],
    )
    assert scheduled(snakemake(*args, str(colours), snakefile=survey["snakefile"])) == {
        "maps": 1,
        "all": 1,
    }


def job_outputs(proc: subprocess.CompletedProcess) -> list[str]:
    """The output paths of every job a dry run lists."""
    paths = []
    for line in proc.stdout.splitlines():
        if line.startswith("    output: "):
            paths += line.removeprefix("    output: ").split(", ")
    return paths


def touch_everything(config: Path, snakefile: Path | None = None) -> None:
    """Bring every job up to date without running it: create its outputs, then let
    ``--touch --forceall`` record them (with their parameters) as made by these settings."""
    for _ in range(5):
        proc = snakemake("-n", "--configfile", str(config), snakefile=snakefile)
        assert proc.returncode == 0, proc.stderr[-3000:]
        outputs = job_outputs(proc)
        if not outputs:
            return
        for path in map(Path, outputs):
            if path.suffix:
                path.parent.mkdir(parents=True, exist_ok=True)
                path.touch()
            else:
                path.mkdir(parents=True, exist_ok=True)
        args = ("--touch", "--forceall", "--cores", "1", "--configfile", str(config))
        proc = snakemake(*args, snakefile=snakefile)
        assert proc.returncode == 0, proc.stderr[-3000:]
    raise AssertionError("jobs still scheduled after touching their outputs five times")


def test_plane_threshold_reruns_only_burial_and_after_in_the_workflow(tmp_path):
    from conftest import write_dive

    dive = write_dive(tmp_path / "dive", name="d1", objects=("o1", "o2"))
    results = tmp_path / "results"
    touch_everything(write_config(tmp_path / "a.yaml", dive, results))
    changed = write_config(tmp_path / "b.yaml", dive, results, burial={"plane_threshold_m": 0.03})
    counts = scheduled(snakemake("-n", "--configfile", str(changed)))
    assert counts.get("burial") == 2, counts
    assert set(counts) - {"all"} <= BURIAL_AND_AFTER, counts
    assert not set(counts) & BEFORE_BURIAL, counts
