"""Scale from monocular poses, trimmed ICP, and symmetry-aware rotation averaging."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from poseidon.aggregate.icp import group_starts, refine_poses, trimmed_icp
from poseidon.aggregate.refine_pose import rank_votes
from poseidon.aggregate.rotation_avg import (
    align_poses,
    average_poses,
    markley_mean,
    ransac_rotation,
)
from poseidon.aggregate.scale import closed_form_scale, ransac_scale
from poseidon.geometry.symmetry import closest_symmetric_rotation, closest_symmetry
from poseidon.geometry.transforms import apply, make_T, rotation_angle

BARREL_SYMS = {
    "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}],
    "symmetries_discrete": [[1, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1]],
}
FOUR_FOLD = {
    "symmetries_discrete": [
        make_T(Rotation.from_euler("z", k * 90, degrees=True).as_matrix(), np.zeros(3))
        .ravel()
        .tolist()
        for k in (1, 2, 3)
    ]
}


def scene(s_true=0.37, n_cams=30, H=5, seed=0):
    """Camera centres (unscaled) and per-hypothesis a = R_cam2world t_obj2cam (meters)."""
    rng = np.random.default_rng(seed)
    centre = np.array([0.4, -0.2, 0.1])
    ang = np.linspace(0, 2.0, n_cams)
    cams_m = np.stack([3 * np.cos(ang), 3 * np.sin(ang), 2 + 0.1 * rng.normal(size=n_cams)], 1)
    b = np.repeat(cams_m / s_true, H, axis=0)
    a = centre - np.repeat(cams_m, H, axis=0)
    return a, b, centre


def test_closed_form_scale_exact_without_noise():
    a, b, _ = scene()
    assert closed_form_scale(a, b) == pytest.approx(0.37, rel=1e-12)


def test_closed_form_equals_the_papers_eq3():
    a, b, _ = scene(H=5)
    rng = np.random.default_rng(1)
    a = a + 0.05 * rng.normal(size=a.shape)
    t_obj = a + b  # the paper's unscaled object translations: t_obj = a + t_cam
    H, t_cam = 5, b[::5]
    dc = t_cam - t_cam.mean(0)
    num = sum(
        dc[i] @ (t_obj[i * H + j] - t_obj.mean(0)) for i in range(len(t_cam)) for j in range(H)
    )
    s_paper = -num / (H * np.sum(dc * dc)) + 1
    assert closed_form_scale(a, b) == pytest.approx(s_paper, rel=1e-10)


def wrong_templates(a: np.ndarray, n_wrong: int, H: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """``n_wrong`` of each frame's H hypotheses replaced the way a wrong template places the
    object: at the wrong distance along the viewing ray, mostly too far (x 1.2-2, else
    x 0.5-0.85), and off the ray (3-25 deg)."""
    a = a.copy()
    bad = np.zeros(len(a), bool)
    for f in range(len(a) // H):
        bad[f * H + rng.choice(H, n_wrong, replace=False)] = True
    for k in np.flatnonzero(bad):
        axis = rng.normal(size=3)
        turn = Rotation.from_rotvec(np.radians(rng.uniform(3, 25)) * axis / np.linalg.norm(axis))
        far = rng.random() < 0.8
        a[k] = turn.apply(a[k]) * (rng.uniform(1.2, 2.0) if far else rng.uniform(0.5, 0.85))
    return a, bad


@pytest.mark.parametrize("n_wrong", [0, 2, 3, 4])
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_ransac_scale_with_most_hypotheses_wrong(n_wrong, seed):
    """0, 40, 60 and 80 % wrong hypotheses (2, 3, 4 of H = 5 in every frame)."""
    a, b, centre = scene(seed=seed)
    rng = np.random.default_rng(100 + seed)
    a = a + 0.03 * rng.normal(size=a.shape)
    a, bad = wrong_templates(a, n_wrong, 5, rng)
    fit = ransac_scale(a, b, threshold=0.15, seed=seed)
    assert abs(fit.s / 0.37 - 1) < 0.02
    assert np.linalg.norm(fit.centre - centre) < 0.05
    assert fit.inliers[~bad].mean() > 0.9
    assert (fit.inliers & bad).sum() <= max(2, 0.1 * bad.sum())
    if n_wrong >= 3:
        # the plain closed form is pulled away by the wrong hypotheses
        assert abs(closed_form_scale(a, b) / 0.37 - 1) > 0.05


def test_ransac_scale_refuses_bad_input():
    a, b, _ = scene()
    with pytest.raises(ValueError, match="at least 2"):
        ransac_scale(a[:1], b[:1])
    with pytest.raises(ValueError, match="non-finite"):
        ransac_scale(np.vstack([a[:-1], [np.nan, 0, 0]]), b)
    with pytest.raises(ValueError, match="one shape"):
        ransac_scale(a, b[:-1])


def test_rotation_average_through_symmetries():
    rng = np.random.default_rng(3)
    R_true = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix()
    copies = []
    for _ in range(20):
        noise = Rotation.from_rotvec(rng.normal(scale=0.03, size=3)).as_matrix()
        spin = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
        flip = np.diag([1.0, -1, -1]) if rng.random() < 0.5 else np.eye(3)
        copies.append(R_true @ noise @ spin @ flip)
    outliers = [Rotation.random(random_state=k).as_matrix() for k in range(6)]
    fit = ransac_rotation(np.array(copies + outliers), BARREL_SYMS, threshold=0.2)
    R = fit.R
    # the axis (z) is what a barrel's pose fixes; compare through the symmetries
    assert rotation_angle(closest_symmetric_rotation(R, R_true, BARREL_SYMS), R_true) < 0.02
    assert fit.inliers[:20].all() and fit.inliers[20:].sum() <= 1
    # without symmetry handling the plain mean of the copies is wrong
    naive = markley_mean(np.array(copies))
    assert rotation_angle(closest_symmetric_rotation(naive, R_true, BARREL_SYMS), R_true) > 0.1


def test_rotation_average_four_fold():
    R_true = Rotation.from_euler("xyz", [1.2, 0.1, -0.4]).as_matrix()
    rng = np.random.default_rng(4)
    quarter = [Rotation.from_euler("z", 90 * k, degrees=True).as_matrix() for k in range(4)]
    copies = [
        R_true @ Rotation.from_rotvec(rng.normal(scale=0.02, size=3)).as_matrix() @ quarter[k % 4]
        for k in range(12)
    ]
    fit = ransac_rotation(np.array(copies), FOUR_FOLD)
    assert rotation_angle(closest_symmetric_rotation(fit.R, R_true, FOUR_FOLD), R_true) < 0.02
    assert fit.inliers.all()


SMOKE_FLOAT_SYMS = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}
"""A body of revolution with no end-for-end symmetry (the smoke float): z up and z down
are different poses."""


def test_rank_votes_keep_the_end_the_frames_best_hypotheses_agree_on():
    """30 frames x 5 hypotheses of a smoke float lying on the floor, as one synthetic dive
    had them: the best hypothesis of 29 frames has the right end up, ranks 1-4 hold the
    other end ever more often (21, 8, 5, 2 right of 30). Counted alike, the wrong end has
    more hypotheses (84 of 150) and wins; weighted by rank (refine_pose.rank_votes), the
    right end does."""
    rng = np.random.default_rng(5)
    R_true = Rotation.from_euler("xyz", [np.pi / 2, 0.0, 0.4]).as_matrix()
    flip = Rotation.from_euler("x", np.pi).as_matrix()
    right_of_30 = [29, 21, 8, 5, 2]
    rotations, keys = [], []
    for frame in range(30):
        for j, n_right in enumerate(right_of_30):
            noise = Rotation.from_rotvec(rng.normal(scale=0.03, size=3)).as_matrix()
            spin = Rotation.from_euler("z", rng.uniform(0, 2 * np.pi)).as_matrix()
            R = R_true @ noise @ spin
            rotations.append(R if frame < n_right else R @ flip)
            keys.append((f"{frame:06d}", j))
    rotations = np.array(rotations)

    def end_error(R):
        return rotation_angle(closest_symmetric_rotation(R, R_true, SMOKE_FLOAT_SYMS), R_true)

    counted = ransac_rotation(rotations, SMOKE_FLOAT_SYMS, 0.2)
    assert end_error(counted.R) > 3.0  # upside down
    weighted = ransac_rotation(rotations, SMOKE_FLOAT_SYMS, 0.2, rank_votes(keys))
    assert end_error(weighted.R) < 0.03
    assert weighted.inliers.sum() == sum(right_of_30)


OFF_AXIS = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0.25, -0.1, 0]}]}
"""A body of revolution whose axis runs 0.27 m beside the object origin (a user's mesh whose
origin is not on its axis)."""


def spin_about_offset_axis(angle: float) -> np.ndarray:
    """The symmetry of OFF_AXIS by ``angle``: rotation about z through (0.25, -0.1, 0)."""
    o = np.array([0.25, -0.1, 0.0])
    R = Rotation.from_euler("z", angle).as_matrix()
    return make_T(R, o - R @ o)


def test_closest_symmetry_carries_the_offset():
    R_ref = Rotation.from_euler("xyz", [0.4, 0.2, -0.3]).as_matrix()
    S_true = spin_about_offset_axis(1.3)
    S = closest_symmetry(R_ref @ S_true[:3, :3], R_ref, OFF_AXIS)
    # the symmetry undoing a 1.3 rad spin about the offset axis is its inverse
    np.testing.assert_allclose(S, np.linalg.inv(S_true), atol=1e-9)


def test_average_of_symmetric_poses_moves_translations_with_rotations():
    rng = np.random.default_rng(11)
    T_true = make_T(Rotation.from_euler("xyz", [1.4, 0.3, -0.7]).as_matrix(), [1.0, 2.0, -0.5])
    # the same view of the object, each described through another symmetry-equivalent pose
    poses = np.stack(
        [
            T_true
            @ spin_about_offset_axis(rng.uniform(-np.pi, np.pi))
            @ make_T(Rotation.from_rotvec(rng.normal(scale=0.01, size=3)).as_matrix(), [0, 0, 0])
            for _ in range(12)
        ]
    )
    T, fit, _ = average_poses(poses, OFF_AXIS, 0.2)
    assert fit.inliers.all()
    # T must itself be T_true @ (a symmetry): the axis line lands where T_true puts it
    axis_pts = np.array([[0.25, -0.1, -0.4], [0.25, -0.1, 0.4]])
    np.testing.assert_allclose(apply(T, axis_pts), apply(T_true, axis_pts), atol=0.01)
    # and every surface point lands on T_true's surface: same distance from the axis
    pts = rng.uniform(-0.3, 0.3, (200, 3))
    local = apply(np.linalg.inv(T_true), apply(T, pts))
    r_est = np.linalg.norm(local[:, :2] - [0.25, -0.1], axis=1)
    r_true = np.linalg.norm(pts[:, :2] - [0.25, -0.1], axis=1)
    np.testing.assert_allclose(r_est, r_true, atol=0.01)
    np.testing.assert_allclose(local[:, 2], pts[:, 2], atol=0.01)
    # aligned rotations with the raw translations' mean put the axis decimetres away
    naive = make_T(fit.R, poses[:, :3, 3].mean(axis=0))
    assert np.abs(apply(naive, axis_pts) - apply(T_true, axis_pts)).max() > 0.1


def test_trimmed_icp_corrects_a_coarse_pose_despite_floor_points():
    mesh = trimesh.creation.cylinder(radius=0.38, height=1.07, sections=64)
    samples, _ = trimesh.sample.sample_surface(mesh, 4000, seed=5)
    T_true = make_T(Rotation.from_euler("x", 80, degrees=True).as_matrix(), [0.2, 0.1, 0.15])
    rng = np.random.default_rng(6)
    visible = apply(T_true, samples)
    visible = visible[visible[:, 2] > -0.05] + rng.normal(scale=0.004, size=(1, 3))
    floor = np.column_stack([rng.uniform(-1, 1, (300, 2)), rng.normal(-0.1, 0.01, 300)])
    cloud = np.vstack([visible, floor])
    T_init = make_T(Rotation.from_euler("xy", [86, 4], degrees=True).as_matrix(), [0.27, 0.05, 0.2])
    res = trimmed_icp(T_init, samples, cloud, t_std=2.0)
    err_t = np.linalg.norm(res.T_obj2world[:3, 3] - T_true[:3, 3])
    axis_err = np.arccos(abs(res.T_obj2world[:3, 2] @ T_true[:3, 2]))
    assert np.linalg.norm(T_init[:3, 3] - T_true[:3, 3]) > 0.08
    assert err_t < 0.02 and axis_err < np.radians(1.5)


ICP_CONF = {
    "icp_t_std": 2.0,
    "icp_rounds": 10,
    "icp_axial_min_points": 30,
    "icp_axial_tol_m": 0.02,
    "icp_cost_tau_m": 0.05,
    "icp_cost_margin": 0.5,
}
BARREL_AXIS = [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]


def drum():
    """A barrel-sized cylinder (r 0.38 m, h 1.07 m), ICP samples and their normals."""
    mesh = trimesh.creation.cylinder(radius=0.38, height=1.07, sections=64)
    samples, faces = trimesh.sample.sample_surface(mesh, 4000, seed=0)
    return mesh, samples, mesh.face_normals[faces]


def seen_cloud(mesh, T, keep, rng, n=20000):
    """Surface points of ``mesh`` at pose ``T`` that ``keep(points_world, normals_world,
    points_obj)`` selects, with 4 mm noise."""
    pts, faces = trimesh.sample.sample_surface(mesh, n, seed=2)
    P, N = apply(T, pts), mesh.face_normals[faces] @ T[:3, :3].T
    sel = keep(P, N, pts)
    return P[sel] + rng.normal(scale=0.004, size=(sel.sum(), 3))


def test_icp_keeps_the_basin_that_explains_the_cloud():
    """A half-buried upright drum: ICP from most (tilted) starts settles as a drum lying
    down; the fixed cloud cost keeps the few upright results, and their depth is right."""
    mesh, samples, normals = drum()
    rng = np.random.default_rng(1)
    T_true = make_T(np.eye(3), [0, 0, 0.045])  # 0.49 m buried
    view = np.array([1.0, 0.3, 0.8]) / np.linalg.norm([1.0, 0.3, 0.8])
    cloud = seen_cloud(mesh, T_true, lambda P, N, _: (P[:, 2] > 0) & (N @ view > 0.05), rng)
    cloud = cloud[rng.choice(len(cloud), 5000, replace=False)]
    starts = []
    for k in range(20):
        ax = np.array([1.0, 0, 0]) + rng.normal(scale=0.05, size=3)
        ax[2] = 0
        tilt = rng.uniform(62, 72) if k < 17 else rng.uniform(20, 30)
        R = Rotation.from_rotvec(np.radians(tilt) * ax / np.linalg.norm(ax)).as_matrix()
        starts.append(make_T(R, T_true[:3, 3] + rng.normal(scale=0.03, size=3)))
    r = refine_poses(np.array(starts), samples, normals, cloud, BARREL_AXIS, ICP_CONF)
    verts = np.asarray(mesh.vertices)
    depth = lambda T: -float(apply(T, verts)[:, 2].min())  # noqa: E731
    upright = np.array([abs(T[2, 2]) > np.cos(np.radians(5)) for T in r.poses])
    assert 2 <= upright.sum() <= 5  # most starts fell into the lying basin
    np.testing.assert_array_equal(r.kept, upright)
    T_kept, _, _ = average_poses(r.poses[r.kept], BARREL_SYMS, 0.2)
    assert depth(T_kept) == pytest.approx(0.49, abs=0.01)
    # the largest rotation cluster of all ICP results (what was averaged before) is wrong
    T_all, _, _ = average_poses(r.poses, BARREL_SYMS, 0.2)
    assert abs(depth(T_all) - 0.49) > 0.25


def upright_drum_starts(n: int):
    """The half-buried upright drum (0.49 m buried) seen from one side, and ``n`` starts 3 cm
    apart: four in five tilted 62-72 deg (ICP takes them to the lying basin), one in five
    20-30 deg (the upright basin)."""
    mesh, samples, normals = drum()
    rng = np.random.default_rng(1)
    T_true = make_T(np.eye(3), [0, 0, 0.045])
    view = np.array([1.0, 0.3, 0.8]) / np.linalg.norm([1.0, 0.3, 0.8])
    cloud = seen_cloud(mesh, T_true, lambda P, N, _: (P[:, 2] > 0) & (N @ view > 0.05), rng)
    cloud = cloud[rng.choice(len(cloud), 5000, replace=False)]
    starts = []
    for k in range(n):
        ax = np.array([1.0, 0, 0]) + rng.normal(scale=0.05, size=3)
        ax[2] = 0
        tilt = rng.uniform(62, 72) if k % 5 else rng.uniform(20, 30)
        R = Rotation.from_rotvec(np.radians(tilt) * ax / np.linalg.norm(ax)).as_matrix()
        starts.append(make_T(R, T_true[:3, 3] + rng.normal(scale=0.03, size=3)))
    return mesh, samples, normals, cloud, np.array(starts)


def upright(poses: np.ndarray) -> np.ndarray:
    """Drum poses turned by symmetry towards the upright one (what refine_pose aligns to)."""
    return align_poses(poses, np.eye(3), BARREL_SYMS)


def assert_same_fit(a, b, mesh, tol_m=0.003):
    """Both results keep the same starts, a depth of 0.49 m and kept poses within ``tol_m``."""
    np.testing.assert_array_equal(a.kept, b.kept)
    assert a.kept.sum() >= 6
    verts = np.asarray(mesh.vertices)
    depth = lambda T: -float(apply(T, verts)[:, 2].min())  # noqa: E731
    T_a, _, _ = average_poses(a.poses[a.kept], BARREL_SYMS, 0.2)
    T_b, _, _ = average_poses(b.poses[b.kept], BARREL_SYMS, 0.2)
    assert depth(T_a) == pytest.approx(0.49, abs=0.01)
    assert abs(depth(T_b) - depth(T_a)) < tol_m
    T_b = align_poses(T_b[None], T_a[:3, :3], BARREL_SYMS)[0]
    assert np.abs(apply(T_b, verts) - apply(T_a, verts)).max() < tol_m


def test_grouped_starts_share_an_icp_and_keep_the_right_basin():
    """From 60 starts of the upright drum, starts within 5 cm and 5 deg share their leader's
    ICP: far fewer ICP runs, the same basin kept, the same depth and pose within 3 mm of
    running ICP from every start."""
    mesh, samples, normals, cloud, starts = upright_drum_starts(60)
    conf = {**ICP_CONF, "icp_group_m": 0.05, "icp_group_deg": 5.0}
    every = refine_poses(starts, samples, normals, cloud, BARREL_AXIS, ICP_CONF)
    grouped = refine_poses(starts, samples, normals, cloud, BARREL_AXIS, conf, upright)
    assert every.runs == 60 and grouped.runs <= 30
    assert_same_fit(every, grouped, mesh)


def test_probed_leaders_that_meet_finish_as_one_in_their_own_basin():
    """The leaders of the 60 upright-drum starts probe 1000 of the 5000 cloud points for 5
    rounds: the lying and upright basins stay apart (the same starts kept), fewer leaders go
    on to the whole cloud, and the kept pose is within 3 mm of the unprobed one."""
    mesh, samples, normals, cloud, starts = upright_drum_starts(60)
    conf = {**ICP_CONF, "icp_group_m": 0.05, "icp_group_deg": 5.0}
    grouped = refine_poses(starts, samples, normals, cloud, BARREL_AXIS, conf, upright)
    conf_probe = {**conf, "icp_probe_points": 1000, "icp_probe_rounds": 5}
    probed = refine_poses(starts, samples, normals, cloud, BARREL_AXIS, conf_probe, upright)
    assert probed.probe_runs == grouped.runs
    assert probed.runs <= 0.7 * grouped.runs  # 16 of 25: the lying basin's slide is free
    assert_same_fit(grouped, probed, mesh)


def test_group_starts_joins_only_within_both_tolerances():
    base = make_T(np.eye(3), [0.0, 0.0, 0.0])
    turned = make_T(Rotation.from_euler("z", 4, degrees=True).as_matrix(), [0.0, 0.0, 0.0])
    far_turn = make_T(Rotation.from_euler("z", 6, degrees=True).as_matrix(), [0.0, 0.0, 0.0])
    moved = make_T(np.eye(3), [0.0, 0.049, 0.0])
    far = make_T(np.eye(3), [0.0, 0.051, 0.0])
    leaders, group = group_starts(
        np.array([base, turned, far_turn, moved, far]), 0.05, np.radians(5)
    )
    np.testing.assert_array_equal(leaders, [0, 2, 4])
    np.testing.assert_array_equal(group, [0, 0, 1, 0, 2])


def test_icp_motion_along_the_axis_needs_end_faces():
    """A drum lying down, its ends unseen, a clump of sediment beyond one end: unchecked
    ICP slides it towards the clump; refine_poses undoes the slide."""
    mesh, samples, normals = drum()
    rng = np.random.default_rng(3)
    T_true = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0, 0, 0.2])
    side = seen_cloud(
        mesh,
        T_true,
        lambda P, N, X: (P[:, 2] > 0.05) & (np.abs(X[:, 2]) < 0.4) & (N[:, 2] > 0),
        rng,
    )
    n = 300
    angle, radius = rng.uniform(0, np.pi, n), rng.uniform(0, 0.3, n)
    clump = apply(
        T_true,
        np.column_stack(
            [radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0.56, 0.75, n)]
        ),
    )
    cloud = np.vstack([side, clump[clump[:, 2] > 0.05]])
    axial = lambda T: float((T[:3, 3] - T_true[:3, 3]) @ T_true[:3, 2])  # noqa: E731
    assert axial(trimmed_icp(T_true, samples, cloud).T_obj2world) > 0.008
    r = refine_poses(T_true[None], samples, normals, cloud, BARREL_AXIS, ICP_CONF)
    assert abs(axial(r.poses[0])) < 1e-3 and r.axial_undone[0] > 0.008


@pytest.mark.parametrize("offset", [0.06, -0.06])
def test_icp_motion_along_the_axis_kept_where_an_end_is_seen(offset):
    mesh, samples, normals = drum()
    rng = np.random.default_rng(3)
    T_true = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0, 0, 0.2])
    view = np.array([0.6, 0, 0.8])  # sees the upper side and the +z end
    cloud = seen_cloud(mesh, T_true, lambda P, N, _: (P[:, 2] > 0.05) & (N @ view > 0.05), rng)
    T0 = T_true @ make_T(np.eye(3), [0, 0, offset])
    r = refine_poses(T0[None], samples, normals, cloud, BARREL_AXIS, ICP_CONF)
    assert np.linalg.norm(r.poses[0][:3, 3] - T_true[:3, 3]) < 0.005
    assert r.axial_undone[0] == 0.0


def test_a_cheaper_mode_of_a_few_icp_results_outvotes_the_flipped_majority():
    """A depth charge standing nose down, 0.15 m of it buried, seen from one side and above,
    with the floor around its base in the cloud: 15 of 18 starts hold it the wrong end up,
    and ICP, being local, leaves them so. Counted alike they win the average; the 3 right
    results fit the cloud clearly better, and better_mode hands the average to them, but not
    at a margin their fit does not clear, and not to one result alone."""
    from poseidon.aggregate.refine_pose import better_mode
    from poseidon.inputs.cad import cad_for

    cad = cad_for({"cad_model": "depth_charge"})
    mesh = cad.load_mesh()
    samples, faces = trimesh.sample.sample_surface(mesh, 4000, seed=0)
    normals = mesh.face_normals[faces]
    rng = np.random.default_rng(3)
    R_true = Rotation.from_euler("xy", [180, 8], degrees=True).as_matrix()
    T_true = make_T(R_true, [0.0, 0.0, 0.351 - 0.15])
    view = np.array([0.6, -0.2, 0.8]) / np.linalg.norm([0.6, -0.2, 0.8])
    cloud = seen_cloud(mesh, T_true, lambda P, N, _: (P[:, 2] > 0) & (N @ view > 0.05), rng)
    cloud = cloud[rng.choice(len(cloud), 3800, replace=False)]
    # the floor the segmentation takes in around the base, which no pose explains: it
    # lifts every cost alike, as on the synthetic dives
    ring = rng.uniform(0.3, 0.6, 1200), rng.uniform(0, 2 * np.pi, 1200)
    skirt = np.column_stack([ring[0] * np.cos(ring[1]), ring[0] * np.sin(ring[1])])
    cloud = np.vstack([cloud, np.column_stack([skirt, rng.uniform(0, 0.05, 1200)])])
    flip = Rotation.from_euler("x", 180, degrees=True).as_matrix()
    starts = []
    for k in range(18):
        noise = Rotation.from_rotvec(rng.normal(scale=0.04, size=3)).as_matrix()
        R = R_true @ noise if k < 3 else R_true @ flip @ noise
        starts.append(make_T(R, T_true[:3, 3] + rng.normal(scale=0.02, size=3)))
    axes = cad.symmetries["symmetries_continuous"]
    r = refine_poses(np.array(starts), samples, normals, cloud, axes, ICP_CONF)
    assert r.kept.sum() >= 10

    def end_error(R):
        return float(np.arccos(np.clip(R[:, 2] @ R_true[:, 2], -1.0, 1.0)))

    T_voted, _, _ = average_poses(r.poses[r.kept], cad.symmetries, 0.2)
    assert end_error(T_voted[:3, :3]) > 2.8  # upside down
    right = np.array([end_error(T[:3, :3]) < 0.3 for T in r.poses])
    assert right.sum() == 3 and r.costs[right].min() < 0.8 * r.costs[r.kept & ~right].min()
    args = (r.poses, r.costs, r.kept, T_voted[:3, :3], cad.symmetries, 0.2)
    mode = better_mode(*args, margin=0.15)
    np.testing.assert_array_equal(mode, r.kept & right)
    T_mode, _, _ = average_poses(r.poses[mode], cad.symmetries, 0.2)
    assert end_error(T_mode[:3, :3]) < 0.15
    assert np.linalg.norm(T_mode[:3, 3] - T_true[:3, 3]) < 0.03
    assert better_mode(*args, margin=0.6) is None
    assert better_mode(*args, margin=0.15, min_results=4) is None
