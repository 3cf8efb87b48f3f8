"""The evaluate stage on hand-made poses: recalls and burial errors worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from poseidon.core.io import read_json, write_json
from poseidon.evaluate.evaluate import run
from poseidon.geometry.transforms import make_T
from poseidon.inputs.cad import load_registry

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])


def gt_poses() -> dict[str, np.ndarray]:
    """Four frames of a barrel 3 m in front of the camera, turned a little each time."""
    out = {}
    for k in range(4):
        c, s = np.cos(0.3 * k), np.sin(0.3 * k)
        R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.diag([1.0, -1.0, -1.0])
        out[f"{k + 1:06d}"] = make_T(R, [0.1 * k, 0.0, 3.0])
    return out


@pytest.fixture
def labelled(tmp_path):
    barrel = load_registry()["barrel"]
    poses = gt_poses()
    gt = {
        "units": "m",
        "burial_depth_m": 0.25,
        "oriented_height_m": 0.5,
        "K": K,
        "width": 640,
        "height": 480,
        "frames": {s: {"T_obj2cam": T} for s, T in poses.items()},
    }
    return tmp_path, barrel, poses, write_json(tmp_path / "gt.json", gt)


def write_stage_files(tmp_path, poses, final, hypotheses, burial):
    cams = {"units": "unscaled", "frames": {s: {"K": K} for s in poses}}
    pose = {"units": "m", "status": "ok", "frames": {s: {"T_obj2cam": T} for s, T in final.items()}}
    hyps = {
        "units": "m",
        "frames": {s: [{"R": T[:3, :3], "t": T[:3, 3]} for T in h] for s, h in hypotheses.items()},
    }
    paths = {k: tmp_path / f"{k}.json" for k in ("cameras", "pose", "hypotheses", "burial")}
    for key, doc in zip(paths, (cams, pose, hyps, burial), strict=True):
        write_json(paths[key], doc)
    return paths


def test_recalls_and_burial_errors_of_a_known_case(labelled):
    """Frames 1-2 exact, frame 3 off by 0.275 object diameters (MSSD passes 5 of the 10
    thresholds, 0.05-0.5 diameters), frame 4 without an estimate (wrong): AR_MSSD
    (1 + 1 + 0.5 + 0) / 4. The monocular top-1 is wrong in frames 1-2 where the second
    hypothesis is right: top-1 AR 0.5, best-of-H 1. Burial 0.30 m against 0.25 m."""
    tmp_path, barrel, poses, gt = labelled
    d = barrel.diameter_bop_m
    stems = sorted(poses)
    shifted = make_T(np.eye(3), [0.275 * d, 0, 0]) @ poses[stems[2]]
    final = {stems[0]: poses[stems[0]], stems[1]: poses[stems[1]], stems[2]: shifted}
    far = make_T(np.eye(3), [0, 0, 2.0])
    hyps = {s: ([far @ poses[s], poses[s]] if i < 2 else [poses[s]]) for i, s in enumerate(stems)}
    burial = {"status": "ok", "burial_depth_m": 0.30, "oriented_height_m": 0.6}
    p = write_stage_files(tmp_path, poses, final, hyps, burial)
    out = run(
        gt=gt, pose=p["pose"], burial=p["burial"], hypotheses=p["hypotheses"],
        cameras=p["cameras"], metrics=tmp_path / "metrics.json", cad=barrel,
        conf={"vsd": False},
    )  # fmt: skip
    multi = out["multiview"]
    assert multi["n_instances"] == 4
    assert multi["ar_mssd"] == pytest.approx((1 + 1 + 0.5 + 0) / 4)
    assert [f["mssd_m"] for f in multi["per_frame"][:3]] == pytest.approx([0, 0, 0.275 * d])
    assert multi["per_frame"][3]["mssd_m"] == float("inf")
    assert out["monocular"]["top1"]["ar_mssd"] == pytest.approx(0.5)
    assert out["monocular"]["best_of_h"]["ar_mssd"] == pytest.approx(1.0)
    assert out["burial"]["depth_error_m"] == pytest.approx(0.05)
    assert out["burial"]["ratio_error"] == pytest.approx(abs(0.30 / 0.6 - 0.25 / 0.5))
    saved = read_json(tmp_path / "metrics.json")
    assert saved["multiview"]["per_frame"][3]["mssd_m"] is None  # JSON has no infinity


def test_a_failed_object_scores_zero_and_has_no_burial_error(labelled):
    tmp_path, barrel, poses, gt = labelled
    burial = {"status": "scale: only 2 registered frame(s) with hypotheses"}
    p = write_stage_files(tmp_path, poses, {}, {}, burial)
    out = run(
        gt=gt, pose=p["pose"], burial=p["burial"], hypotheses=p["hypotheses"],
        cameras=p["cameras"], metrics=tmp_path / "metrics.json", cad=barrel,
        conf={"vsd": False},
    )  # fmt: skip
    assert out["status"] == burial["status"]
    assert out["multiview"]["ar_mssd"] == 0 and out["monocular"]["top1"]["ar_mssd"] == 0
    assert out["burial"] == {"depth_gt_m": 0.25, "depth_error_m": None, "ratio_error": None}
