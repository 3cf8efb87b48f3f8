"""The dive's scores against labels: metrics.csv, Table 2 and Figures 12 and 13, from hand-made
metrics.json files (CONTRACTS.md)."""

from __future__ import annotations

import cv2
import numpy as np
import pandas as pd
import pytest

from poseidon.core.io import write_json
from poseidon.evaluate.results_table import (
    TABLE2_COLUMNS,
    histogram_2d,
    histograms,
    metrics_table,
    pearson,
    table2_markdown,
    table_2,
)
from poseidon.evaluate.results_table import run as run_results_table


def metrics_doc(n, mono, best, multi, est=None, gt=0.3, height=1.0, status="ok") -> dict:
    """A metrics.json: ``n`` instances, (vsd, mssd, mspd) recalls, burial estimate ``est``."""

    def ar(v):
        return {"n_instances": n, "ar_vsd": v[0], "ar_mssd": v[1], "ar_mspd": v[2]}

    doc = {
        "status": status,
        "cad_model": "barrel",
        "monocular": {"top1": ar(mono), "best_of_h": ar(best), "per_frame": []},
        "multiview": {**ar(multi), "per_frame": []},
    }
    if est is None:
        doc["burial"] = {"depth_gt_m": gt, "depth_error_m": None, "ratio_error": None}
    else:
        doc["burial"] = {
            "depth_est_m": est,
            "depth_gt_m": gt,
            "depth_error_m": abs(est - gt),
            "ratio_error": abs(est - gt) / height,
        }
    return doc


METRICS = {
    "o1": metrics_doc(10, (0.2, 0.3, 0.4), (0.5, 0.6, 0.7), (0.4, 0.5, 0.7), est=0.25, gt=0.35),
    "o2": metrics_doc(30, (0.1, 0.2, 0.5), (0.3, 0.4, 0.8), (0.3, 0.4, 0.6), est=0.40, gt=0.36),
    "o3": metrics_doc(20, (0.0, 0.1, 0.1), (0.1, 0.2, 0.2), (0.0, 0.0, 0.0), status="scale: x"),
}


def test_metrics_table_has_a_row_per_labelled_object():
    t = metrics_table(METRICS)
    assert t["object_id"].tolist() == ["o1", "o2", "o3"]
    assert t["mono_ar_mssd"].tolist() == [0.3, 0.2, 0.1]
    assert t["mono_best_ar_mspd"].tolist() == [0.7, 0.8, 0.2]
    np.testing.assert_allclose(t["burial_depth_error_m"][:2], [-0.10, 0.04])
    np.testing.assert_allclose(t["abs_burial_depth_error_m"][:2], [0.10, 0.04])
    assert t.iloc[2][["burial_depth_m", "burial_ratio_error"]].isna().all()
    assert t["labelled_burial_depth_m"][2] == 0.3


def test_table2_pools_instances_and_averages_burial_errors():
    t2 = table_2(
        metrics_table(METRICS), pd.Series(["segment: provided; pose: foundpose; sfm: colmap"])
    )
    assert list(t2.columns) == TABLE2_COLUMNS
    mono, multi = t2.iloc[0], t2.iloc[1]
    assert (mono.estimate_type, multi.estimate_type) == ("monocular", "multiview")
    # recalls pooled over the 60 instances: the instance-weighted mean of the objects'
    assert mono.ar_vsd == pytest.approx((10 * 0.2 + 30 * 0.1 + 20 * 0.0) / 60)
    assert multi.ar_mspd == pytest.approx((10 * 0.7 + 30 * 0.6) / 60)
    assert multi.n_instances == 60 and multi.n_objects == 3
    assert multi.mean_burial_depth_error_m == pytest.approx(0.07)
    assert multi.mean_burial_ratio_error == pytest.approx(0.07)
    assert multi.n_burial_estimates == 2 and np.isnan(mono.mean_burial_depth_error_m)
    assert (multi.pose_backend, multi.reconstruction, mono.reconstruction) == (
        "foundpose",
        "colmap",
        "-",
    )
    md = table2_markdown(t2, "Dive d1")
    assert "| multiview | all | foundpose | colmap | 0.217 | 0.283 | 0.417 | 7.0 | 0.070 |" in md
    assert "| monocular | all | foundpose | - | 0.083 | 0.183 | 0.350 | - | - |" in md
    assert len(t2) == 2  # no low_confidence column: no row of unflagged objects


def test_pearson():
    x = np.array([0.1, 0.2, 0.3, 0.4])
    assert pearson(x, 2 * x + 1) == pytest.approx(1.0)
    assert pearson(x, -x) == pytest.approx(-1.0)
    # deviations (-3, -1, 1, 3) and (1, -3, 3, -1) x 0.05: their products sum to 0
    assert pearson(x, [0.3, 0.1, 0.4, 0.2]) == pytest.approx(0.0, abs=1e-12)
    # (-3, -1, 1, 3) . (-1, -3, 1, 3) = 16, over |.| |.| = 20
    assert pearson(x, [0.2, 0.1, 0.3, 0.4]) == pytest.approx(0.8)
    assert np.isnan(pearson([0.1, 0.2], [0.2, 0.3])) and np.isnan(pearson(x, np.ones(4)))
    assert pearson([0.1, 0.2, np.nan, 0.4], [0.1, 0.2, 0.5, 0.3]) == pytest.approx(
        pearson([0.1, 0.2, 0.4], [0.1, 0.2, 0.3])
    )


def test_histograms_are_drawn(tmp_path):
    rng = np.random.default_rng(0)
    gt = rng.uniform(0.1, 0.6, 40)
    t = pd.DataFrame(
        {"labelled_burial_depth_m": gt, "burial_depth_m": gt - 0.05 + rng.normal(0, 0.05, 40)}
    )
    for draw, name in ((histograms, "h.png"), (histogram_2d, "h2.png")):
        img = cv2.imread(str(draw(t, tmp_path / name, "Dive d1")))
        assert img is not None and min(img.shape[:2]) > 300
    few = histogram_2d(t.iloc[:2], tmp_path / "few.png")
    assert cv2.imread(str(few)) is not None


def test_run_results_table_writes_every_output(tmp_path):
    paths = {oid: write_json(tmp_path / f"{oid}.json", m) for oid, m in METRICS.items()}
    table = pd.DataFrame(
        {"object_id": ["o1", "o2", "o3", "o4"], "backends": ["pose: foundpose; sfm: colmap"] * 4}
    )
    table.to_csv(tmp_path / "burial.csv", index=False)
    names = {
        "metrics": "metrics.csv",
        "table2": "table2.csv",
        "table2_md": "table2.md",
        "hist": "h.png",
        "hist2d": "h2.png",
    }
    outputs = {k: tmp_path / v for k, v in names.items()}
    t2 = run_results_table(
        object_metrics=list(paths.values()), table=tmp_path / "burial.csv", **outputs,
        labelled={oid: "gt.json" for oid in paths}, title="Dive d1",
    )  # fmt: skip
    assert pd.read_csv(outputs["metrics"])["object_id"].tolist() == ["o1", "o2", "o3"]
    back = pd.read_csv(outputs["table2"])
    assert back["ar_mssd"].tolist() == pytest.approx(t2["ar_mssd"].tolist())
    assert outputs["table2_md"].read_text().startswith("### Dive d1")
    assert all(cv2.imread(str(outputs[k])) is not None for k in ("hist", "hist2d"))


def test_table2_has_a_row_without_the_flagged_objects():
    metrics = {
        **METRICS,
        "o4": metrics_doc(10, (0.1, 0.1, 0.1), (0.2, 0.2, 0.2), (0.1, 0.2, 0.3), est=0.9, gt=0.4),
    }
    t = metrics_table(metrics).assign(low_confidence=[False, False, True, True])
    t2 = table_2(t)
    assert t2["objects"].tolist() == ["all", "all", "not flagged"]
    everything, trusted = t2.iloc[1], t2.iloc[2]
    assert everything.mean_burial_depth_error_m == pytest.approx((0.10 + 0.04 + 0.5) / 3)
    assert trusted.mean_burial_depth_error_m == pytest.approx(0.07)
    assert trusted.n_objects == 2 and trusted.n_instances == 40
    assert trusted.ar_mssd == pytest.approx((10 * 0.5 + 30 * 0.4) / 40)
    md = table2_markdown(t2)
    assert "| multiview | not flagged (n = 2) | - | - | 0.325 | 0.425 | 0.625 | 7.0 |" in md
    assert "Flagged low confidence (or without an estimate): 2." in md


def test_run_results_table_takes_the_flags_from_the_dive_table(tmp_path):
    paths = {oid: write_json(tmp_path / f"{oid}.json", m) for oid, m in METRICS.items()}
    table = pd.DataFrame(
        {
            "object_id": ["o1", "o2", "o3"],
            "backends": ["pose: foundpose; sfm: colmap"] * 3,
            "low_confidence": [True, False, True],
        }
    )
    table.to_csv(tmp_path / "burial.csv", index=False)
    names = ("metrics", "table2", "table2_md", "hist", "hist2d")
    outputs = {k: tmp_path / f"{k}.out" for k in names}
    outputs.update(hist=tmp_path / "h.png", hist2d=tmp_path / "h2.png")
    t2 = run_results_table(
        object_metrics=list(paths.values()), table=tmp_path / "burial.csv", **outputs,
        labelled={oid: "gt.json" for oid in paths},
    )  # fmt: skip
    assert pd.read_csv(outputs["metrics"])["low_confidence"].tolist() == [True, False, True]
    assert t2.iloc[2].n_objects == 1
    assert t2.iloc[2].mean_burial_depth_error_m == pytest.approx(0.04)
