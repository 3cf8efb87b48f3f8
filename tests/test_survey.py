"""The dive's burial table, its GeoPackage and the summary, from hand-made stage files.

``object_results`` writes the files the upstream stages would (images, masks, hypotheses,
cameras, clouds) for a known pose, then runs scale, refine_pose and burial on them; the
other survey tests build on it.
"""

from __future__ import annotations

import json
from pathlib import Path

import geopandas as gpd
import numpy as np
import open3d as o3d
import pandas as pd
import pytest

from poseidon.aggregate import uncertainty
from poseidon.aggregate.uncertainty import frame_subsets
from poseidon.core.io import read_json, write_json
from poseidon.survey.dive_table import COLUMNS, dive_table, read_table, to_geodataframe
from poseidon.survey.dive_table import run as run_dive_table
from poseidon.survey.summary import run as run_summary
from survey_scene import (
    BY_OBJECT,
    LAT0,
    LON0,
    REFINE,
    SETTINGS,
    aggregate,
    object_results,
    write_cloud,
)


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> dict:
    """Results of a dive: two objects with stage files (one labelled), one whose scale
    failed, and one refused by the input checks (its position unreadable)."""
    root = tmp_path_factory.mktemp("results") / "d1"
    a = object_results(root / "barrel_01", depth=0.25, seed=0)
    b = object_results(root / "barrel_02", depth=0.35, seed=1, label=False)
    write_json(
        root / "barrel_03" / "burial.json",
        {
            "units": "m",
            "stage": "burial",
            "status": "scale: only 2 registered frame(s) with hypotheses",
            "cad_model": "barrel",
            "frames_registered": 2,
        },
    )
    rows = [
        {
            "object_id": "barrel_01",
            "cad_model": "barrel",
            "lat": LAT0,
            "lon": LON0,
            "depth_m": 890.0,
        },
        {
            "object_id": "barrel_02",
            "cad_model": "barrel",
            "lat": LAT0 + 5e-4,
            "lon": LON0,
            "depth_m": 891.0,
        },
        {
            "object_id": "barrel_03",
            "cad_model": "barrel",
            "lat": LAT0,
            "lon": LON0 + 0.02,
            "depth_m": None,
        },
        {"object_id": "bad_04", "cad_model": "barrel", "lat": "n/a", "lon": LON0, "depth_m": None},
    ]
    report = {
        "dive": "d1",
        "settings": SETTINGS,
        "objects": ["barrel_01", "barrel_02", "barrel_03"],
        "skipped": {"bad_04": "objects.csv line 5, column 'lat': expected a number"},
        "rows": rows,
    }
    files = {
        o: {k: str(p[k]) for k in ("burial", "masks", "hypotheses", "cameras")}
        for o, p in (("barrel_01", a), ("barrel_02", b))
    }
    files["barrel_01"]["gt"] = str(a["gt"])
    files["barrel_03"] = {"burial": str(root / "barrel_03" / "burial.json")}
    write_json(root / "input_report.json", report)
    return {"root": root, "report": report, "files": files, "a": a, "b": b}


def test_table_has_a_row_per_object_in_sheet_order(dive):
    t = dive_table(dive["report"], dive["files"])
    assert list(t.columns) == COLUMNS
    assert t["object_id"].tolist() == ["barrel_01", "barrel_02", "barrel_03", "bad_04"]
    assert t["status"].tolist()[:3] == [
        "ok",
        "ok",
        "scale: only 2 registered frame(s) with hypotheses",
    ]
    assert t["status"][3].startswith("input: objects.csv line 5")
    ok = t.iloc[:2]
    np.testing.assert_allclose(ok["burial_depth_m"], [0.25, 0.35], atol=0.02)
    assert (ok["frames_used"] == 6).all() and t["frames_used"][2] == 2
    assert ok["backends"].tolist() == ["segment: provided; pose: foundpose; sfm: colmap"] * 2
    assert t.iloc[2:][["burial_depth_m", "burial_ratio", "confidence"]].isna().all().all()
    assert t["labelled_burial_depth_m"][0] == 0.25 and np.isnan(t["labelled_burial_depth_m"][1])
    assert t["burial_depth_error_m"][0] == pytest.approx(t["burial_depth_m"][0] - 0.25)
    # 2021-07-02 is 74 years after mid-1947 and 60 after mid-1961
    np.testing.assert_allclose(t["burial_rate_min_cm_yr"][:2], 100 * ok["burial_depth_m"] / 74)
    np.testing.assert_allclose(t["burial_rate_max_cm_yr"][:2], 100 * ok["burial_depth_m"] / 60)
    # barrel_01 and _02 are 56 m apart: one region; barrel_03 is 1.9 km east, alone
    assert t["region"].tolist() == ["R1", "R1", "", ""]
    assert (ok["tilt_deg"] > 70).all() and (ok["confidence"] > 0.5).all()


EVIDENCE_KEYS = {
    "n_inlier_hypotheses", "n_inlier_frames", "depth_spread_m", "depth_bootstrap_std_m",
    "icp_depth_change_m", "icp_refined", "scale_inlier_fraction", "scale_residual_median_m",
    "scale_rel_std", "scale_depth_sigma_m", "rotation_inlier_fraction", "rotation_spread_rad",
    "camera_height_m", "floor_coverage", "cad_seen_fraction", "cloud_fit_fraction",
    "cloud_fit_fraction_upper", "cloud_fit_rmse_m", "cloud_size_ratio", "silhouette_fit_median",
    "frames_registered_fraction",
    "plane_rmse_m", "plane_inlier_fraction", "silhouette_iou", "silhouette_iou_monocular",
    "silhouette_frames", "visible_height_m", "horizontal_extent_m", "upright_slenderness",
}  # fmt: skip


def _strict_json(path: Path) -> dict:
    """The file parsed with NaN and Infinity refused (they are not JSON)."""

    def refuse(name):
        raise ValueError(f"{path.name}: {name} in JSON")

    return json.loads(Path(path).read_text(), parse_constant=refuse)


def test_burial_json_holds_evidence_interval_and_flag(dive):
    a = dive["a"]
    b = _strict_json(a["burial"])
    assert set(b["evidence"]) == EVIDENCE_KEYS
    e = b["evidence"]
    # a clean object: floor all round, the cloud on the posed CAD, 6 frames agreeing
    assert e["floor_coverage"] == 1.0 and e["cloud_fit_fraction"] > 0.95
    assert e["n_inlier_frames"] == 6 and e["depth_spread_m"] < 0.03
    assert e["silhouette_frames"] == 6  # every frame has its mask
    assert e["camera_height_m"] == pytest.approx(1.8, abs=0.02)  # views() puts them at 1.8 m
    assert e["cloud_size_ratio"] == pytest.approx(1.0, abs=0.02)  # the true scale
    assert e["upright_slenderness"] < 1.5, e  # a drum: no slender column
    lo, hi = b["burial_depth_interval_m"]
    assert lo < b["burial_depth_m"] < hi and lo <= 0.25 <= hi and hi - lo < 0.3
    assert not b["low_confidence"] and 0.5 < b["confidence"] <= 1.0
    pose = _strict_json(a["pose"])
    assert len(pose["hypotheses"]) == pose["n_hypotheses"]
    assert sum(h["inlier"] for h in pose["hypotheses"]) == pose["n_inliers"]


def test_an_object_with_inconsistent_hypotheses_and_a_floor_laden_cloud_is_flagged(tmp_path):
    p = object_results(tmp_path / "barrel_09", depth=0.3, seed=2)
    hyps = json.loads(p["hypotheses"].read_text())
    rng = np.random.default_rng(9)
    for k, stem in enumerate(sorted(hyps["frames"])):
        for j, h in enumerate(hyps["frames"][stem]):
            if k >= 3 or j > 0:  # frames 4-6 and every other template: the wrong range
                h["t"] = (np.asarray(h["t"]) * rng.uniform(1.3, 2.0)).tolist()
    write_json(p["hypotheses"], hyps)
    obj = o3d.io.read_point_cloud(str(p["clouds"]["cloud_object"]))
    floor = np.asarray(o3d.io.read_point_cloud(str(p["clouds"]["cloud_floor"])).points)
    near = floor[np.linalg.norm(floor[:, :2], axis=1) < 1.5 / 0.4][:3000]
    write_cloud(p["clouds"]["cloud_object"], np.vstack([np.asarray(obj.points), near]))
    b = aggregate(p)
    e = b["evidence"]
    assert e["scale_inlier_fraction"] < 0.3 and e["cloud_fit_fraction"] < 0.7
    assert b["low_confidence"] and b["confidence"] < 0.5
    assert b["predicted_error_m"] > 0.13
    # the row says why: the pose explains none of the cloud, and 80 % of the hypotheses
    # disagree on the scale (4 of 5 templates per frame and 3 of 6 frames got wrong ranges)
    named = {r["term"]: r for r in b["confidence_reasons"]}
    assert b["confidence_reasons"][0]["term"] == "cloud_mostly_unexplained"
    assert "80 % of the hypotheses disagree on the scale" in named["scale_outliers"]["why"]


def test_a_dense_failure_reaches_the_row_through_the_cloud_report(tmp_path):
    """Masks and hypotheses made without the cloud (the provided or grounded_sam backends)
    are fine, but dense failed: scale passes the dense stage's reason on, not "no floor"."""
    p = object_results(tmp_path / "barrel_08", depth=0.3, seed=1)
    why = "dense: no depth passed the consistency check across views"
    seg = write_json(
        tmp_path / "cloud_segmentation.json", {"stage": "segment_cloud", "status": why}
    )
    b = aggregate(p, seg)
    assert read_json(p["scale"])["status"] == why and read_json(p["scale"])["s"] is None
    assert b["status"] == why and b["low_confidence"]


def test_failed_object_is_flagged_without_numbers(dive):
    t = dive_table(dive["report"], dive["files"])
    assert t["low_confidence"].tolist() == [False, False, True, True]
    assert t.iloc[2:][["confidence", "burial_depth_lo_m", "predicted_error_m"]].isna().all().all()
    assert (t.iloc[2:]["confidence_reasons"] == "").all()
    ok = t.iloc[:2]
    assert (ok["burial_depth_lo_m"] < ok["burial_depth_m"]).all()
    assert (ok["burial_depth_m"] < ok["burial_depth_hi_m"]).all()
    # the largest share first, with the centimeters it adds (a fifth of the hypotheses of
    # these clean drums fall outside the scale's consensus: 0.1 m per unit, 2 cm)
    for cell in ok["confidence_reasons"]:
        assert cell.startswith("20 % of the hypotheses disagree on the scale (+2 cm); ")


def test_old_burial_json_without_a_flag_is_refused(dive, tmp_path):
    old = json.loads(Path(dive["files"]["barrel_01"]["burial"]).read_text())
    del old["low_confidence"]
    path = write_json(tmp_path / "burial.json", old)
    files = {**dive["files"], "barrel_01": {"burial": str(path)}}
    with pytest.raises(ValueError, match="barrel_01: burial.json has status ok but no low_conf"):
        dive_table(dive["report"], files)


def test_geopackage_reads_back_as_wgs84_points(dive, tmp_path):
    out = {
        k: tmp_path / n
        for k, n in (("csv", "burial.csv"), ("gpkg", "burial.gpkg"), ("reg", "regions.csv"))
    }
    objects = list(dive["files"])
    lists = {k: [dive["files"][o].get(k) for o in objects] for k in BY_OBJECT}
    labelled = {o: f["gt"] for o, f in dive["files"].items() if "gt" in f}
    table = run_dive_table(
        report=dive["root"] / "input_report.json", **lists, table=out["csv"], gpkg=out["gpkg"],
        regions=out["reg"], objects=objects, labelled=labelled,
    )  # fmt: skip
    gdf = gpd.read_file(out["gpkg"])
    assert gdf.crs.to_epsg() == 4326
    assert set(COLUMNS) <= set(gdf.columns)
    assert gdf["object_id"].tolist() == table["object_id"].tolist()
    points = gdf.geometry[:3]
    assert (points.geom_type == "Point").all()
    np.testing.assert_allclose(points.x, table["lon"][:3])
    np.testing.assert_allclose(points.y, table["lat"][:3])
    assert gdf.geometry[3] is None or gdf.geometry[3].is_empty
    np.testing.assert_allclose(gdf["burial_depth_m"][:2], table["burial_depth_m"][:2])
    assert gdf["low_confidence"].dtype == bool
    assert gdf["low_confidence"].tolist() == table["low_confidence"].tolist()
    regions = pd.read_csv(out["reg"])
    assert regions["region"].tolist() == ["R1"] and regions["n_objects"][0] == 2
    assert regions["burial_depth_mean_m"][0] == pytest.approx(table["burial_depth_m"][:2].mean())
    csv = pd.read_csv(out["csv"])
    assert csv["object_id"].tolist() == table["object_id"].tolist()
    assert read_table(out["csv"])["low_confidence"].tolist() == [False, False, True, True]


def test_table_without_dump_years_or_regions(dive):
    report = {**dive["report"], "settings": {"name": "d1", "date": "2021-07-02"}}
    t = dive_table(report, dive["files"], {"region_distance_m": 10.0})
    assert t["burial_rate_min_cm_yr"].isna().all() and (t["region"] == "").all()


def test_summary_joins_dives(dive, tmp_path):
    t1 = dive_table(dive["report"], dive["files"])
    t2 = t1.assign(dive="d2").iloc[:2]
    t1.to_csv(tmp_path / "a.csv", index=False)
    t2.to_csv(tmp_path / "b.csv", index=False)
    s = run_summary(tables=[tmp_path / "a.csv", tmp_path / "b.csv"], summary=tmp_path / "s.csv")
    assert s["dive"].tolist() == ["d1"] * 4 + ["d2"] * 2
    assert pd.read_csv(tmp_path / "s.csv")["object_id"].tolist() == s["object_id"].tolist()
    assert to_geodataframe(s).crs.to_epsg() == 4326


def test_uncertainty_over_frame_subsets_reaches_the_table(dive, tmp_path):
    a = dive["a"]
    conf = {"n_subsets": 3, "fraction": 0.7, "seed": 1}
    stages = {"refine_pose": REFINE}
    out = uncertainty.run(
        hypotheses=a["hypotheses"], cameras=a["cameras"],
        cloud_object=a["clouds"]["cloud_object"], cloud_floor=a["clouds"]["cloud_floor"],
        masks=a["masks"], masks_dir=a["masks"].parent / "masks",
        uncertainty=tmp_path / "u.json", cad=a["cad"], conf=conf, stages=stages,
    )  # fmt: skip
    assert out["status"] == "ok" and out["n_ok"] == 3 and len(out["subsets"]) == 3
    assert all(len(s["frames"]) == 4 for s in out["subsets"])
    assert len({tuple(s["frames"]) for s in out["subsets"]}) > 1
    depths = [s["burial_depth_m"] for s in out["subsets"]]
    assert out["burial_depth_std_m"] == pytest.approx(np.std(depths, ddof=1))
    assert out["burial_depth_mean_m"] == pytest.approx(0.25, abs=0.03)
    assert 0 < out["burial_depth_std_m"] < 0.05
    files = {
        **dive["files"],
        "barrel_01": {**dive["files"]["barrel_01"], "uncertainty": str(tmp_path / "u.json")},
    }
    t = dive_table(dive["report"], files)
    assert t["burial_depth_std_m"][0] == pytest.approx(out["burial_depth_std_m"])
    assert t["burial_rate_std_cm_yr"][0] == pytest.approx(100 * out["burial_depth_std_m"] / 74)
    assert np.isnan(t["burial_depth_std_m"][1])


def test_frame_subsets_are_reproducible():
    stems = [f"{i:06d}" for i in range(10)]
    a, b = frame_subsets(stems, 6, 0.7, 3), frame_subsets(stems, 6, 0.7, 3)
    assert a == b and len(a) == 6 and all(len(s) == 7 and s == sorted(s) for s in a)
    assert frame_subsets(stems[:3], 2, 0.5, 0) == [stems[:3]] * 2
