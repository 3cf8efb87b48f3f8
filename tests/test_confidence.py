"""The evidence of a burial depth and the confidence score built on it, on known geometry."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
import yaml
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from conftest import REPO
from poseidon.aggregate.confidence import (
    TERMS,
    UNEXPLAINED_KNEE,
    WHY,
    predicted_error,
    reasons,
    score,
    terms,
)
from poseidon.aggregate.evidence import (
    cloud_similarity,
    cloud_support,
    floor_coverage,
    frame_bootstrap,
    hypothesis_depths,
    robust_std,
    upper_half,
    upright_slenderness,
)
from poseidon.aggregate.scale import scale_spread
from poseidon.geometry.transforms import apply, make_T

EVIDENCE = {
    "depth_spread_m": 0.02,
    "icp_depth_change_m": -0.06,
    "scale_depth_sigma_m": 0.01,
    "plane_rmse_m": 0.008,
    "floor_coverage": 0.75,
    "cloud_fit_fraction": 0.6,
    "cad_seen_fraction": 0.5,
    "rotation_inlier_fraction": 0.4,
    "scale_inlier_fraction": 0.3,
    "cloud_size_ratio": 0.88,
}
WEIGHTS = {
    "depth_spread": 0.5,
    "icp_depth_change": 0.5,
    "scale_depth_sigma": 1.0,
    "plane_rmse": 1.0,
    "floor_gap": 0.04,
    "cloud_unexplained": 0.05,
    "cad_unseen": 0.0,
    "rotation_outliers": 0.0,
    "scale_outliers": 0.1,
}


def test_terms_read_the_evidence():
    t = terms(EVIDENCE)
    assert t["icp_depth_change"] == pytest.approx(0.06)  # either direction is a disagreement
    assert t["floor_gap"] == pytest.approx(0.25)
    assert t["cloud_unexplained"] == pytest.approx(0.4)
    assert t["scale_outliers"] == pytest.approx(0.7)
    assert t["size_mismatch"] == pytest.approx(0.12)  # too small or too big alike
    assert t["cloud_mostly_unexplained"] is None  # whether ICP ran is not said
    refined = terms({**EVIDENCE, "icp_refined": True, "cloud_fit_fraction": 0.3})
    assert refined["cloud_mostly_unexplained"] == pytest.approx(0.35)
    fits = terms({**EVIDENCE, "icp_refined": True, "cloud_fit_fraction": 0.7})
    assert fits["cloud_mostly_unexplained"] == 0.0
    monocular = terms({**EVIDENCE, "icp_refined": False, "cloud_fit_fraction": 0.3})
    assert monocular["cloud_mostly_unexplained"] == 0.0
    unseen = terms({**EVIDENCE, "icp_refined": True, "cad_seen_fraction": 0.1})
    assert unseen["cad_mostly_unseen"] == pytest.approx(0.2)
    assert terms({**EVIDENCE, "icp_refined": True})["cad_mostly_unseen"] == 0.0
    assert terms({**EVIDENCE, "scale_depth_sigma_m": None})["scale_depth_sigma"] is None
    assert terms({k: v for k, v in EVIDENCE.items() if k != "floor_coverage"})["floor_gap"] is None


def test_predicted_error_is_the_weighted_sum():
    conf = {"weights": WEIGHTS, "threshold_m": 0.1}
    # 0.5*0.02 + 0.5*0.06 + 0.01 + 0.008 + 0.04*0.25 + 0.05*0.4 + 0.1*0.7
    assert predicted_error(EVIDENCE, conf) == pytest.approx(0.158)


def test_missing_evidence_counts_as_the_threshold_where_it_is_weighted():
    conf = {"weights": WEIGHTS, "threshold_m": 0.1}
    no_scale = {**EVIDENCE, "scale_depth_sigma_m": None}
    assert predicted_error(no_scale, conf) == pytest.approx(0.158 - 0.01 + 0.1)
    unweighted = {**WEIGHTS, "scale_depth_sigma": 0.0}
    assert predicted_error(no_scale, {**conf, "weights": unweighted}) == pytest.approx(0.148)


def test_flag_and_confidence_around_the_threshold():
    conf = {"weights": WEIGHTS, "threshold_m": 0.158}
    at = score(EVIDENCE, conf)
    assert at["confidence"] == pytest.approx(0.5) and not at["low_confidence"]
    above = score(EVIDENCE, {**conf, "threshold_m": 0.079})
    assert above["low_confidence"] and above["confidence"] == pytest.approx(1 / 5)
    clean = {**EVIDENCE, "icp_depth_change_m": 0.0, "scale_inlier_fraction": 1.0}
    below = score(clean, conf)
    assert not below["low_confidence"] and below["confidence"] > 0.8


def test_the_reasons_name_what_makes_up_the_predicted_error_largest_first():
    """burial.json's ``confidence_reasons``: a mousetrap ICP moved 38 cm, with an outline
    that fits the masks poorly, says so first, in words and with the share each adds."""
    conf = {"weights": {**WEIGHTS, "silhouette_poor": 1.0, "icp_depth_change": 0.37}}
    conf["threshold_m"] = 0.092
    moved = {**EVIDENCE, "icp_depth_change_m": 0.378, "silhouette_iou": 0.52}
    moved.update(silhouette_iou_monocular=0.32, plane_rmse_m=0.004)
    out = score(moved, conf)
    why = out["confidence_reasons"]
    # 0.37 * 0.378 = 0.140 (the IoU is under the knee: the move counts in full), then
    # 0.1 * (1 - 0.3) = 0.070 for the scale outliers, 1.0 * (0.65 - 0.52) = 0.130
    assert [r["term"] for r in why[:3]] == ["icp_depth_change", "silhouette_poor", "scale_outliers"]
    assert why[0]["error_m"] == pytest.approx(0.13986)
    assert why[1]["error_m"] == pytest.approx(0.13)
    assert "38 cm" in why[0]["why"] and "IoU 0.52" in why[1]["why"] and "70 %" in why[2]["why"]
    # every term that adds 5 mm or more is named, down to the 1 cm ones (depth spread, scale,
    # floor gap): all but the plane's 4 mm, and together the rest of the predicted error
    assert len(why) == 7 and "plane_rmse" not in [r["term"] for r in why]
    assert sum(r["error_m"] for r in why) == pytest.approx(out["predicted_error_m"] - 0.004)
    missing = reasons({**moved, "scale_depth_sigma_m": None}, conf)
    assert any(r["term"] == "scale_depth_sigma" and "no evidence" in r["why"] for r in missing)
    assert set(WHY) == set(TERMS)


def test_bad_confidence_settings_are_refused():
    with pytest.raises(ValueError, match="unknown terms"):
        score(EVIDENCE, {"weights": {"depth_sprad": 1.0}, "threshold_m": 0.1})
    with pytest.raises(ValueError, match="positive"):
        score(EVIDENCE, {"weights": WEIGHTS, "threshold_m": 0.0})


def test_robust_std_ignores_a_wild_value():
    rng = np.random.default_rng(0)
    x = rng.normal(scale=0.02, size=4000)
    assert robust_std(x) == pytest.approx(0.02, rel=0.05)
    assert robust_std(np.r_[x[:40], 5.0]) == pytest.approx(robust_std(x[:40]), rel=0.1)
    assert robust_std([0.3]) == 0.0


def test_frame_bootstrap_resamples_frames_not_hypotheses():
    # 10 frames of 5 identical hypotheses: the mean varies as over 10 draws, not 50
    values = np.repeat(np.arange(10.0), 5)
    frames = np.repeat([f"{k:06d}" for k in range(10)], 5).tolist()
    boot = frame_bootstrap(values, frames, n=4000, seed=1)
    assert np.std(boot) == pytest.approx(np.std(np.arange(10.0)) / np.sqrt(10), rel=0.1)
    assert frame_bootstrap(np.full(6, 0.2), ["a"] * 3 + ["b"] * 3, n=50).std() < 1e-12


def test_scale_spread_of_a_clean_and_an_unobservable_scale():
    rng = np.random.default_rng(2)
    ang = np.linspace(0, 2.0, 20)
    cams = np.stack([3 * np.cos(ang), 3 * np.sin(ang), np.full(20, 2.0)], axis=1)
    b = cams / 0.37
    a = np.array([0.4, -0.2, 0.1]) - cams + rng.normal(scale=0.03, size=(20, 3))
    frames = [str(k) for k in range(20)]
    rel = scale_spread(a, b, frames, seed=0)
    assert 0 < rel < 0.01
    noisy = scale_spread(a + rng.normal(scale=0.3, size=a.shape), b, frames, seed=0)
    assert noisy > 3 * rel
    assert scale_spread(a[:2], b[:2], frames[:2]) is None


def test_hypothesis_depths_of_known_poses():
    box = trimesh.creation.box(extents=(0.4, 0.4, 1.0))
    verts = np.asarray(box.vertices)
    T_floor = make_T(Rotation.from_euler("x", 20, degrees=True).as_matrix(), [1.0, 2.0, 3.0])
    poses = [T_floor @ make_T(np.eye(3), [0, 0, z]) for z in (0.5, 0.3, 0.8)]
    np.testing.assert_allclose(hypothesis_depths(verts, np.array(poses), T_floor), [0, 0.2, 0])


def test_floor_coverage_counts_the_sides_holding_floor():
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-2, 2, (4000, 2)), np.zeros(4000)])
    assert floor_coverage(pts, 0.5, 2.0) == 1.0
    assert floor_coverage(pts[pts[:, 0] > 0], 0.5, 2.0) == pytest.approx(0.5)
    assert floor_coverage(pts[np.hypot(pts[:, 0], pts[:, 1]) < 0.5], 0.5, 2.0) == 0.0


def test_cloud_support_of_a_half_seen_and_a_misplaced_cylinder():
    """A drum (0.3 m radius, 1 m long) lying on the floor, its +y half seen with 5 mm noise,
    the CAD sampled as burial samples it (3000 points, 2.9 cm apart). On the right pose the
    whole cloud is within 2 cm of the CAD's surface, where the distance to the nearest
    sample left 0.2-0.5 of such clouds out; 15 cm to the side, most of it is not."""
    mesh = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64)
    surface, _ = trimesh.sample.sample_surface(mesh, 3000, seed=0)
    T = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0, 0, 0.5])
    pts, _ = trimesh.sample.sample_surface(mesh, 6000, seed=1)
    posed = apply(T, pts)
    cloud = posed[posed[:, 1] > 0]
    cloud = cloud + np.random.default_rng(2).normal(scale=0.005, size=cloud.shape)
    s = cloud_support(mesh, surface, T, cloud, np.eye(4), 0.02)
    assert s["cloud_fit_fraction"] > 0.99 and s["cloud_fit_rmse_m"] < 0.007
    to_samples = cKDTree(apply(T, surface)).query(cloud)[0]
    assert np.mean(to_samples < 0.02) < 0.9  # what the samples' spacing made of it
    assert s["cad_seen_fraction"] == pytest.approx(0.5, abs=0.05)
    moved = cloud_support(mesh, surface, T, cloud + [0, 0.15, 0], np.eye(4), 0.02)
    assert moved["cloud_fit_fraction"] < 0.5 and moved["cad_seen_fraction"] < 0.3
    assert s["cloud_fit_fraction_upper"] > 0.99 and moved["cloud_fit_fraction_upper"] < 0.5
    empty = cloud_support(mesh, surface, T, np.zeros((0, 3)), np.eye(4), 0.02)
    assert empty["cloud_fit_rmse_m"] is None and empty["cad_seen_fraction"] == 0.0


def test_upper_half_is_cut_at_half_the_clouds_height_and_falls_back_to_the_whole_cloud():
    rng = np.random.default_rng(7)
    h = np.concatenate([rng.uniform(0.0, 0.6, 995), [5.0] * 5])  # five strays 5 m up
    upper = upper_half(h)
    assert abs(h[upper].min() - 0.3) < 0.01  # half the 99th percentile (0.6), not of 5 m
    assert upper.sum() == pytest.approx(505, abs=30)
    assert upper_half(h[:60]).all()  # fewer than 50 points above the cut: the whole cloud
    assert upper_half(-h).all()  # nothing above the floor


@pytest.mark.parametrize("k", [0.85, 1.0, 1.12])
def test_cloud_size_ratio_reads_a_wrong_scale_off_a_half_buried_drum(k):
    """A drum lying half buried, its cloud seen from one side (5 mm noise, 5 % stray floor
    points) in a world scaled by k (the scale stage's error), the pose 1 cm and 2 deg off
    where rigid ICP left it: the CAD's best similarity onto the cloud has the size k, within
    2 % (the noise is 1.3 % of the radius)."""
    mesh = trimesh.creation.cylinder(radius=0.38, height=1.07, sections=64)
    surface, _ = trimesh.sample.sample_surface(mesh, 20000, seed=0)
    rng = np.random.default_rng(4)
    T_true = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0.4, -0.2, 0.1])
    pts, faces = trimesh.sample.sample_surface(mesh, 20000, seed=2)
    P, N = apply(T_true, pts), mesh.face_normals[faces] @ T_true[:3, :3].T
    seen = P[(P[:, 2] > 0) & (N @ np.array([0.3, 0.5, 0.8]) > 0.1)]
    n_stray = len(seen) * 5 // 95  # floor left in the object cloud, up to 1 m around it
    stray = np.column_stack(
        [rng.uniform([-0.6, -1.2], [1.4, 0.8], (n_stray, 2)), rng.normal(0, 0.01, n_stray)]
    )
    cloud = k * np.vstack([seen, stray]) + rng.normal(scale=0.005, size=(len(seen) + len(stray), 3))
    T_icp = make_T(
        Rotation.from_euler("xyz", [2, -1, 1], degrees=True).as_matrix() @ T_true[:3, :3],
        k * T_true[:3, 3] + [0.01, 0.0, -0.005],
    )
    assert cloud_similarity(surface, T_icp, cloud)[0] == pytest.approx(k, abs=0.02)
    assert cloud_similarity(surface, T_icp, cloud[:40]) is None


def half_buried_drum():
    """A drum lying half buried: its CAD, surface samples, its true pose, its cloud (the upper
    surface seen, 4 mm noise, plus the floor the segmentation took in around it: 30 % of the
    cloud, near the most a right pose left unexplained on the synthetic dives, 0.31) and
    evidence as clean as on a right pose."""
    mesh = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64)
    surface, _ = trimesh.sample.sample_surface(mesh, 4000, seed=0)
    rng = np.random.default_rng(5)
    T_true = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0.0, 0.0, 0.0])
    pts, faces = trimesh.sample.sample_surface(mesh, 12000, seed=1)
    P, N = apply(T_true, pts), mesh.face_normals[faces] @ T_true[:3, :3].T
    seen = P[(P[:, 2] > 0.02) & (N[:, 2] > 0.2)]
    n_floor = len(seen) * 3 // 7
    ring = rng.uniform(0.35, 0.7, n_floor) * rng.choice([-1, 1], n_floor)
    floor = np.column_stack([rng.uniform(-0.6, 0.6, n_floor), ring, np.zeros(n_floor)])
    cloud = np.vstack([seen, floor]) + rng.normal(scale=0.004, size=(len(seen) + n_floor, 3))
    clean = {
        "depth_spread_m": 0.002,
        "icp_depth_change_m": 0.01,
        "scale_depth_sigma_m": 0.002,
        "plane_rmse_m": 0.005,
        "floor_coverage": 1.0,
        "cad_seen_fraction": 0.5,
        "rotation_inlier_fraction": 0.8,
        "scale_inlier_fraction": 0.8,
        "cloud_size_ratio": 1.02,
        "icp_refined": True,
        "silhouette_iou": 0.8,
        "silhouette_iou_monocular": 0.8,
        "upright_slenderness": 0.4,  # lying half sunk: 0.38 m up, 1.07 m long
    }
    return mesh, surface, T_true, cloud, clean


def test_an_icp_fit_beside_most_of_the_cloud_is_flagged_with_the_shipped_weights():
    """The half-buried drum. ICP left on the right pose: the config's score stays below the
    threshold. ICP settled 0.3 m to the side and 5 cm low, on a rim of the cloud (every other
    term as clean as on the right pose): flagged, by the share of the cloud it leaves
    unexplained alone (most of the CAD is unseen there too, which flags it as well)."""
    conf = yaml.safe_load((REPO / "config/config.yaml").read_text())["burial"]["confidence"]
    mesh, surface, T_true, cloud, clean = half_buried_drum()
    right = {**clean, **cloud_support(mesh, surface, T_true, cloud, np.eye(4), 0.02)}
    T_beside = make_T(T_true[:3, :3], [0.0, 0.3, -0.05])
    beside = {**clean, **cloud_support(mesh, surface, T_beside, cloud, np.eye(4), 0.02)}
    assert 0.25 < 1 - right["cloud_fit_fraction"] < 0.45
    assert terms(right)["cloud_mostly_unexplained"] == 0.0
    assert not score(right, conf)["low_confidence"]
    assert terms(beside)["cloud_mostly_unexplained"] > 0.15
    assert score(beside, conf)["low_confidence"]
    weights = {**conf["weights"], "cad_mostly_unseen": 0.0}
    assert score(beside, {**conf, "weights": weights})["low_confidence"]
    weights["cloud_mostly_unexplained"] = 0.0
    assert not score(beside, {**conf, "weights": weights})["low_confidence"]


def test_sediment_at_a_right_fits_base_is_not_taken_for_a_fit_beside_the_cloud():
    """The half-buried drum with a skirt of sediment along its base that the segmentation
    took in (a band 0.3-0.45 m from the axis, up to 8 cm above the floor, half the cloud, as
    near the base of a depth charge on a murky synthetic dive). On the right pose more than
    the knee of the whole cloud is unexplained, which, read on the whole cloud, flags the
    object; its upper half, where only the drum can be, is explained, so the shipped weights
    leave it unflagged. ICP settled beside the cloud leaves most of that upper half
    unexplained and is still flagged."""
    conf = yaml.safe_load((REPO / "config/config.yaml").read_text())["burial"]["confidence"]
    mesh, surface, _, _, clean = half_buried_drum()
    T_true = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0.0, 0.0, 0.0])
    pts, faces = trimesh.sample.sample_surface(mesh, 12000, seed=1)
    P, N = apply(T_true, pts), mesh.face_normals[faces] @ T_true[:3, :3].T
    seen = P[(P[:, 2] > 0.08) & (N[:, 2] > 0.2)]
    rng = np.random.default_rng(6)
    n = len(seen)
    side = rng.uniform(0.31, 0.45, n) * rng.choice([-1, 1], n)
    skirt = np.column_stack([rng.uniform(-0.55, 0.55, n), side, rng.uniform(0.0, 0.08, n)])
    cloud = np.vstack([seen, skirt]) + rng.normal(scale=0.004, size=(len(seen) + n, 3))
    right = {**clean, **cloud_support(mesh, surface, T_true, cloud, np.eye(4), 0.02)}
    assert 1 - right["cloud_fit_fraction"] > UNEXPLAINED_KNEE + 0.02
    assert 1 - right["cloud_fit_fraction_upper"] < 0.05
    whole = {k: v for k, v in right.items() if k != "cloud_fit_fraction_upper"}
    assert score(whole, conf)["low_confidence"]
    assert terms(right)["cloud_mostly_unexplained"] == 0.0
    assert not score(right, conf)["low_confidence"]
    T_beside = make_T(T_true[:3, :3], [0.0, 0.3, -0.05])
    beside = {**clean, **cloud_support(mesh, surface, T_beside, cloud, np.eye(4), 0.02)}
    assert 1 - beside["cloud_fit_fraction_upper"] > 0.5
    assert score(beside, conf)["low_confidence"]


def test_a_cad_held_up_where_the_cameras_saw_nothing_is_flagged_with_the_shipped_weights():
    """The half-buried drum posed whole on the floor (0.3 m up: burial depth 0). Even with
    its cloud (whole and upper half) as well explained as by the right pose, most of the
    posed CAD has no cloud near it: flagged by that share alone, while the right pose leaves
    the unseen side only."""
    conf = yaml.safe_load((REPO / "config/config.yaml").read_text())["burial"]["confidence"]
    mesh, surface, T_true, cloud, clean = half_buried_drum()
    right = {**clean, **cloud_support(mesh, surface, T_true, cloud, np.eye(4), 0.02)}
    held_up = {
        **clean,
        **cloud_support(
            mesh, surface, make_T(T_true[:3, :3], [0.0, 0.0, 0.3]), cloud, np.eye(4), 0.02
        ),
        "cloud_fit_fraction": right["cloud_fit_fraction"],
        "cloud_fit_fraction_upper": right["cloud_fit_fraction_upper"],
    }
    assert 1 - right["cad_seen_fraction"] < 0.6, right["cad_seen_fraction"]
    assert terms(right)["cad_mostly_unseen"] == 0.0
    assert not score(right, conf)["low_confidence"]
    assert terms(held_up)["cad_mostly_unseen"] > 0.15, held_up["cad_seen_fraction"]
    assert score(held_up, conf)["low_confidence"]
    without = {**conf, "weights": {**conf["weights"], "cad_mostly_unseen": 0.0}}
    assert not score(held_up, without)["low_confidence"]
    monocular = {**held_up, "icp_refined": False}
    assert terms(monocular)["cad_mostly_unseen"] == 0.0


def test_an_icp_move_the_masks_confirm_stops_counting_against_the_object():
    conf = {"weights": {"icp_depth_change": 1.0}, "threshold_m": 0.1}
    moved = {**EVIDENCE, "icp_depth_change_m": -0.2}
    confirmed = {**moved, "silhouette_iou": 0.82, "silhouette_iou_monocular": 0.55}
    assert predicted_error(confirmed, conf) == pytest.approx(0.0)
    partly = {**moved, "silhouette_iou": 0.82, "silhouette_iou_monocular": 0.77}
    assert predicted_error(partly, conf) == pytest.approx(0.1)  # half of the 0.1 gain
    worse = {**moved, "silhouette_iou": 0.5, "silhouette_iou_monocular": 0.8}
    assert predicted_error(worse, conf) == pytest.approx(0.2)
    assert predicted_error(moved, conf) == pytest.approx(0.2)  # no silhouettes: in full
    # ICP moved the right way and stopped short: a gain, but a final fit below the knee
    short = {**moved, "silhouette_iou": 0.6, "silhouette_iou_monocular": 0.35}
    assert predicted_error(short, conf) == pytest.approx(0.2)
    assert terms(confirmed)["silhouette_miss"] == pytest.approx(0.18)
    assert terms(confirmed)["silhouette_poor"] == 0.0
    assert terms(short)["silhouette_poor"] == pytest.approx(0.05)


def test_a_silhouette_just_past_the_knee_confirms_little_of_an_icp_move():
    """Normal seed 28's rocket: 18.8 cm off, ICP moved its depth 7.3 cm and its silhouette
    IoU from 0.274 to 0.656, just past the 0.65 knee. A hard knee excused the whole move;
    the confirmation now grows over 0.65-0.70."""
    conf = {"weights": {"icp_depth_change": 1.0}, "threshold_m": 0.1}
    moved = {**EVIDENCE, "icp_depth_change_m": 0.073, "silhouette_iou_monocular": 0.274}
    expected = {0.64: 0.073, 0.656: 0.073 * 0.88, 0.675: 0.073 * 0.5, 0.70: 0.0, 0.9: 0.0}
    for iou, error in expected.items():
        got = predicted_error({**moved, "silhouette_iou": iou}, conf)
        assert got == pytest.approx(error, abs=1e-9), iou
    # the gain still counts: at a full fit, half the 0.1 gain excuses half the move
    half = {**moved, "silhouette_iou": 0.75, "silhouette_iou_monocular": 0.70}
    assert predicted_error(half, conf) == pytest.approx(0.0365)


def test_a_slender_object_standing_on_end_is_flagged_where_a_lying_one_is_not():
    """A 0.99 m rocket of 0.18 m width, nose down and a third buried, stands 3.6 widths tall
    above the floor: its size is pinned only by its narrow width, so its buried end is not
    known to better than a few per cent of its visible height, and the shipped weights flag
    it on that alone. The same rocket lying half sunk, and a drum on end, stay below the
    knee (1.5) and unflagged on otherwise clean evidence."""
    conf = yaml.safe_load((REPO / "config/config.yaml").read_text())["burial"]["confidence"]
    rocket = trimesh.creation.cylinder(radius=0.0915, height=0.99, sections=32).vertices
    drum = trimesh.creation.cylinder(radius=0.381, height=1.067, sections=32).vertices
    tilt = Rotation.from_rotvec([0.12, 0.05, 0.0]).as_matrix()
    on_end = upright_slenderness(rocket, make_T(tilt, [0.0, 0.0, 0.495 - 0.33]))
    lying = upright_slenderness(
        rocket, make_T(Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix(), [0, 0, 0.0])
    )
    drum_on_end = upright_slenderness(drum, make_T(tilt, [0.0, 0.0, 0.5335 - 0.1]))
    assert on_end["visible_height_m"] == pytest.approx(0.66, abs=0.03)
    assert 3.0 < on_end["upright_slenderness"] < 3.8, on_end
    assert lying["upright_slenderness"] < 0.2 and drum_on_end["upright_slenderness"] < 1.5
    clean = {
        "depth_spread_m": 0.002, "icp_depth_change_m": 0.01, "scale_depth_sigma_m": 0.002,
        "plane_rmse_m": 0.005, "floor_coverage": 1.0, "cloud_fit_fraction": 0.7,
        "cad_seen_fraction": 0.5, "rotation_inlier_fraction": 0.8,
        "scale_inlier_fraction": 0.8, "cloud_size_ratio": 1.02, "icp_refined": True,
        "silhouette_iou": 0.8, "silhouette_iou_monocular": 0.8,
    }  # fmt: skip
    assert score({**clean, **on_end}, conf)["low_confidence"]
    assert not score({**clean, **lying}, conf)["low_confidence"]
    assert not score({**clean, **drum_on_end}, conf)["low_confidence"]
    assert terms({**clean, **drum_on_end})["upright_slender"] == 0.0
