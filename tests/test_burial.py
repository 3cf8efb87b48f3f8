"""Seafloor plane fit and burial measures against known geometry."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from poseidon.aggregate.burial import burial_measures, object_in_floor
from poseidon.aggregate.evidence import cloud_similarity, outward_noise, robust_std
from poseidon.aggregate.measures import axis_tilt, buried_volume_fraction, sized_in
from poseidon.aggregate.refine_pose import size_correction
from poseidon.geometry.plane import fit_plane, floor_frame, orient_towards
from poseidon.geometry.transforms import apply, invert, make_T
from poseidon.inputs.cad import coated


def test_plane_fit_recovers_a_known_tilt():
    rng = np.random.default_rng(0)
    tilt = np.radians(12.0)
    n_true = np.array([np.sin(tilt), 0, np.cos(tilt)])
    xy = rng.uniform(-2, 2, (3000, 2))
    u = np.cross(n_true, [0, 1, 0])
    pts = xy[:, :1] * u + xy[:, 1:] * np.array([0, 1, 0]) + 0.5 * n_true
    pts += rng.normal(scale=0.01, size=(len(pts), 1)) * n_true
    junk = rng.uniform(-2, 2, (600, 3)) + [0, 0, 1.0]  # an object standing on the floor
    plane = fit_plane(np.vstack([pts, junk]), threshold=0.05)
    plane = orient_towards(plane, np.array([[0, 0, 5.0]]))
    angle = np.degrees(np.arccos(np.clip(plane.normal @ n_true, -1, 1)))
    assert angle < 0.5
    assert plane.distance(np.array([0.5 * n_true]))[0] == pytest.approx(0.0, abs=0.005)
    assert plane.inliers[:3000].mean() > 0.98


def test_normal_turned_towards_the_cameras():
    pts = np.column_stack([np.random.default_rng(1).uniform(-1, 1, (200, 2)), np.zeros(200)])
    plane = fit_plane(pts)
    assert orient_towards(plane, np.array([[0, 0, -3.0]])).normal[2] == pytest.approx(-1.0)
    assert orient_towards(plane, np.array([[0, 0, 3.0]])).normal[2] == pytest.approx(1.0)


def test_burial_depth_of_a_known_pose_is_exact():
    box = trimesh.creation.box(extents=(0.4, 0.6, 1.0))
    # tilted 30 degrees about x, centre 0.1 m above a floor that is itself tilted in the world
    R = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    T_obj2floor = make_T(R, [0, 0, 0.1])
    T_floor2world = make_T(Rotation.from_euler("y", 20, degrees=True).as_matrix(), [1, 2, 3])
    T_obj2world = T_floor2world @ T_obj2floor
    m = burial_measures(box, object_in_floor(T_obj2world, T_floor2world))
    # lowest corner: -(0.3 sin30 + 0.5 cos30) + 0.1
    expected = 0.3 * np.sin(np.radians(30)) + 0.5 * np.cos(np.radians(30)) - 0.1
    assert m["burial_depth_m"] == pytest.approx(expected, abs=1e-12)
    assert m["oriented_height_m"] == pytest.approx(2 * (expected + 0.1), abs=1e-12)
    assert m["burial_ratio"] == pytest.approx(expected / (2 * (expected + 0.1)))
    assert m["tilt_deg"] == pytest.approx(30.0)


def test_object_above_the_floor_is_not_buried():
    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    m = burial_measures(box, make_T(np.eye(3), [0, 0, 0.25]))
    assert m["burial_depth_m"] == 0.0 and m["buried_volume_fraction"] == 0.0


def test_buried_volume_fraction_of_a_half_buried_cylinder():
    cyl = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=128)
    assert buried_volume_fraction(cyl, make_T(np.eye(3), [0, 0, 0.0])) == pytest.approx(0.5)
    assert buried_volume_fraction(cyl, make_T(np.eye(3), [0, 0, 0.25])) == pytest.approx(0.25)
    lying = make_T(Rotation.from_euler("x", 90, degrees=True).as_matrix(), [0, 0, 0.0])
    assert buried_volume_fraction(cyl, lying) == pytest.approx(0.5, abs=1e-3)
    assert axis_tilt(lying) == pytest.approx(np.pi / 2)


def test_floor_frame_puts_the_anchor_on_the_plane():
    pts = np.column_stack([np.random.default_rng(2).uniform(-1, 1, (300, 2)), np.full(300, 0.2)])
    plane = orient_towards(fit_plane(pts), np.array([[0, 0, 4.0]]))
    T = floor_frame(plane, np.array([0.3, -0.1, 0.9]))
    np.testing.assert_allclose(T[:3, 3], [0.3, -0.1, 0.2], atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-9)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize("k", [0.9, 1.1])
def test_a_drum_in_a_world_off_scale_is_measured_at_its_own_size(k):
    """An upright drum (r 0.3 m, 1 m tall) buried 0.35 m under a tilted floor, in a world scaled by
    k about an origin 3 m away (the scale stage's error): its cloud is the wall and cap a camera
    above one side sees (3 mm noise) and floor strays (10 % of it, within 0.6 m of the wall).
    Rigid ICP leaves the metric CAD with its cap on the cloud's cap, so its depth is off by (1 -
    k) times the visible 0.65 m; measured on the CAD resized onto the cloud, in the floor frame
    divided by the size ratio, the depth is within 1 cm of the truth."""
    rng = np.random.default_rng(7)
    mesh = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64)
    surface, _ = trimesh.sample.sample_surface(mesh, 20000, seed=0)
    T_floor = make_T(Rotation.from_euler("x", 10, degrees=True).as_matrix(), [2.0, 1.0, -3.0])
    T_floor_k = make_T(T_floor[:3, :3], k * T_floor[:3, 3])
    pts, faces = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    P = pts + [0.2, -0.1, 0.15]
    N = mesh.face_normals[faces]
    seen = P[(P[:, 2] > 0) & (N @ np.array([0.6, 0.0, 0.8]) > 0.1)]
    n_stray = len(seen) // 9
    ring = rng.uniform(0.32, 0.9, n_stray) * rng.choice([-1, 1], n_stray)
    stray = np.column_stack([ring, rng.uniform(-0.9, 0.9, n_stray), np.zeros(n_stray)])
    cloud_floor = np.vstack([seen, stray]) + rng.normal(scale=0.003, size=(len(seen) + n_stray, 3))
    cloud = apply(T_floor_k, k * cloud_floor)
    tip = Rotation.from_euler("xy", [1.0, -0.5], degrees=True).as_matrix()
    T_rigid_floor = make_T(tip, [0.2 * k, -0.1 * k, 0.65 * k - 0.5])
    T_rigid = T_floor_k @ T_rigid_floor
    rigid = burial_measures(mesh, invert(T_floor_k) @ T_rigid)["burial_depth_m"]
    assert abs(rigid - 0.35) > 0.05
    similarity = cloud_similarity(surface, T_rigid, cloud)
    assert similarity[0] == pytest.approx(k, abs=0.012)
    sized = burial_measures(mesh, sized_in(T_rigid, T_floor_k, *similarity))
    assert sized["burial_depth_m"] == pytest.approx(0.35, abs=0.01)
    assert sized["oriented_height_m"] == pytest.approx(1.0, abs=0.01)
    # a camera 2.4 m above the drum's cap: its distance to the drum, k times off in the
    # scaled world, is back in meters for the resized CAD
    T_cam = make_T(np.eye(3), [0.5, -0.3, 3.2])
    T_cam_k = T_floor_k @ make_T(np.eye(3), k * T_cam[:3, 3])
    true = np.linalg.norm((invert(T_cam) @ make_T(np.eye(3), [0.2, -0.1, 0.15]))[:3, 3])
    in_cam = sized_in(T_rigid, T_cam_k, *similarity)
    assert np.linalg.norm(in_cam[:3, 3]) == pytest.approx(true, rel=0.01)
    assert np.linalg.norm((invert(T_cam_k) @ T_rigid)[:3, 3]) / true - 1 == pytest.approx(
        k - 1, abs=0.02
    )


def test_a_crust_shows_as_size_unless_the_cad_is_grown_by_it():
    """A drum lying on its side under a 2 cm crust, at the true scale, seen from above one
    side (3 mm noise): against the bare CAD the similarity takes the crust for a scale 5-6 %
    off; against the CAD grown by the crust its ratio is 1."""
    mesh = trimesh.creation.cylinder(radius=0.3, height=1.0, sections=64)
    T = make_T(Rotation.from_euler("y", 90, degrees=True).as_matrix(), [0.4, 0.2, 0.1])
    crust = coated(mesh, 0.02)
    pts, faces = trimesh.sample.sample_surface(crust, 20000, seed=1)
    seen = pts[crust.face_normals[faces] @ (T[:3, :3].T @ [0.5, 0.0, 0.85]) > 0.2]
    cloud = apply(T, seen) + np.random.default_rng(2).normal(scale=0.003, size=(len(seen), 3))
    bare, _ = trimesh.sample.sample_surface(mesh, 20000, seed=0)
    grown, _ = trimesh.sample.sample_surface(crust, 20000, seed=0)
    assert cloud_similarity(bare, T, cloud)[0] > 1.04
    assert cloud_similarity(grown, T, cloud)[0] == pytest.approx(1.0, abs=0.006)


def _upright_cylinder_cloud(radius, height, noise, behind, seed, k=1.08):
    """A cylinder standing 0.1 m deep in the floor, seen from five cameras along an arc 2.5 m
    off and 1.8 m up, in a world ``k`` times too large; ``behind`` of its side's points lie
    2-9 cm inside it (towards its axis), as stereo put half of an upright depth charge's
    cloud on the synthetic dives. Returns (the CAD's samples, their normals, the scaled
    pose, the scaled cloud)."""
    rng = np.random.default_rng(seed)
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=64)
    T = make_T(np.eye(3), [0.0, 0.0, height / 2 - 0.1])
    pts, faces = trimesh.sample.sample_surface(mesh, 8000, seed=seed)
    P, N = apply(T, pts), mesh.face_normals[faces]
    arc = np.radians(np.linspace(-40, 40, 5))
    cams = np.column_stack([2.5 * np.sin(arc), -2.5 * np.cos(arc), np.full(5, 1.8)])
    to_cam = cams[None] - P[:, None]
    seen = (np.einsum("pcj,pj->pc", to_cam, N) > 0.2 * np.linalg.norm(to_cam, axis=2)).any(1)
    seen &= P[:, 2] > 0
    P, N = P[seen], N[seen]
    pushed = (np.abs(N[:, 2]) < 0.5) & (rng.random(len(P)) < behind)
    P = P - (pushed * rng.uniform(0.02, 0.09, len(P)))[:, None] * N * [1, 1, 0]
    P = P + rng.normal(scale=noise, size=P.shape)
    surface, sampled = trimesh.sample.sample_surface(mesh, 20000, seed=1)
    return surface, mesh.face_normals[sampled], make_T(np.eye(3), k * T[:3, 3]), k * P


def test_a_cloud_behind_its_curved_side_does_not_shrink_the_cad():
    """An upright depth charge (0.22 m radius) whose side's cloud lies 2-9 cm inside it for
    55 % of its points: the symmetric similarity shrinks the CAD more than 10 %; leaving out
    the points more than 2 cm inside brings k within 1.5 % of the scale's error."""
    surface, normals, T, cloud = _upright_cylinder_cloud(0.22, 0.70, 0.005, 0.55, 1)
    assert cloud_similarity(surface, T, cloud)[0] / 1.08 - 1 < -0.10
    one_sided = cloud_similarity(surface, T, cloud, normals_obj=normals, inside_m=0.02)
    assert one_sided[0] / 1.08 - 1 == pytest.approx(0.0, abs=0.015)


def test_a_noisy_unbiased_cloud_is_not_grown_by_the_cut():
    """An upright depth charge whose cloud has 2 cm of noise and no bias: the fixed 2 cm cut
    leaves out the noise's inner tail and grows the CAD more than 3 %; with the tail test
    (under 3 % of the points beyond three sigmas inside) the symmetric fit stays, within 1 %,
    and the report says so, with the one-sided ratio it turned down."""
    surface, normals, T, cloud = _upright_cylinder_cloud(0.22, 0.70, 0.02, 0.0, 0)
    kw = dict(normals_obj=normals, inside_m=0.02)
    assert cloud_similarity(surface, T, cloud, **kw)[0] / 1.08 - 1 > 0.03
    report = {}
    tested = cloud_similarity(surface, T, cloud, tail_sigmas=3.0, report=report, **kw)
    assert tested[0] / 1.08 - 1 == pytest.approx(0.0, abs=0.01)
    assert report["fit"] == "symmetric" and report["inner_tail"] < 0.03
    assert report["one_sided_ratio"] / 1.08 - 1 > 0.03


def test_the_tail_test_keeps_the_one_sided_fit_of_a_cloud_behind_its_side():
    """The 55 %-behind cloud of 0.5 cm noise: over a tenth of its points lie beyond three
    sigmas inside, so the one-sided fit stays, k within 1.5 %, where the symmetric fit is more
    than 10 % small."""
    surface, normals, T, cloud = _upright_cylinder_cloud(0.22, 0.70, 0.005, 0.55, 1)
    kw = dict(normals_obj=normals, inside_m=0.02, tail_sigmas=3.0)
    report = {}
    fitted = cloud_similarity(surface, T, cloud, report=report, **kw)
    assert fitted[0] / 1.08 - 1 == pytest.approx(0, abs=0.015)
    assert report["fit"] == "one_sided" and report["inner_tail"] > 0.10
    assert report["symmetric_ratio"] / 1.08 - 1 < -0.10


def test_outward_noise_is_read_from_the_peak_of_a_biased_sample():
    """Depths of a 1 cm normal, 55 % of them pushed 2-9 cm further in, about a surface 4 cm
    off the peak: the noise comes back within 20 % of 1 cm either way (the mode's own
    scatter), where the points outside the surface give 5 cm and the MAD of all 3.9 cm."""
    rng = np.random.default_rng(0)
    d = rng.normal(scale=0.01, size=4000)
    pushed = rng.random(len(d)) < 0.55
    d[pushed] -= rng.uniform(0.02, 0.09, int(pushed.sum()))
    assert outward_noise(d) == pytest.approx(0.01, rel=0.2)
    assert outward_noise(d + 0.04) == pytest.approx(0.01, rel=0.2)
    assert np.median((d + 0.04)[d + 0.04 > 0]) / 0.6745 > 0.04
    assert robust_std(d) > 0.03


def test_the_symmetric_fit_stays_where_the_cut_keeps_too_few_points():
    """The same cloud with ``min_kept`` 1: the cut leaves points out, so the symmetric fit is
    returned, as it is where outward noise has pushed the CAD off the cloud."""
    surface, normals, T, cloud = _upright_cylinder_cloud(0.22, 0.70, 0.005, 0.55, 1)
    symmetric = cloud_similarity(surface, T, cloud)
    kept_all = cloud_similarity(surface, T, cloud, normals_obj=normals, inside_m=0.02, min_kept=1.0)
    assert kept_all[0] == symmetric[0]


@pytest.mark.parametrize(
    ("min_diameter", "expected", "fit"), [(0.3, 0.0, "one_sided"), (0.5, -0.13, "symmetric")]
)
def test_the_one_sided_size_fit_is_for_models_at_least_so_wide(
    tmp_path, min_diameter, expected, fit
):
    """refine_pose's sizing of that depth charge (a 0.44 m wide CAD): one-sided with
    ``size_inside_min_diameter_m`` 0.3 (k within 1.5 %), symmetric with 0.5 (13 % small);
    pose.json's ``size_correction.fit`` names the fit used."""
    from poseidon.aggregate.refine_pose import default_conf, sizing
    from poseidon.inputs.cad import CadModel

    path = tmp_path / "charge.ply"
    trimesh.creation.cylinder(radius=0.22, height=0.70, sections=64).export(path)
    cad = CadModel("charge", path, "charge", 0.44, 0.70, None, "charge", 0.83)
    _, _, T, cloud = _upright_cylinder_cloud(0.22, 0.70, 0.005, 0.55, 1)
    conf = {**default_conf, "coat_m": 0.0, "size_inside_min_diameter_m": min_diameter}
    sized = sizing(T, cad, cloud, True, conf)
    assert sized["ratio"] / 1.08 - 1 == pytest.approx(expected, abs=0.015)
    assert sized["fit"]["fit"] == fit
    assert (fit == "symmetric") == ("size_inside_min_diameter_m" in sized["fit"]["why"])


@pytest.mark.parametrize(("radius", "height"), [(0.38, 1.07), (0.09, 0.99)])
def test_the_one_sided_fit_leaves_an_unbiased_cloud_as_it_is(radius, height):
    """A drum and a thin rocket whose clouds carry 1 cm of noise and no bias: the one-sided
    fit gives k within 1 % of the truth, as the symmetric one does."""
    surface, normals, T, cloud = _upright_cylinder_cloud(radius, height, 0.01, 0.0, 0)
    one_sided = cloud_similarity(surface, T, cloud, normals_obj=normals, inside_m=0.02)
    assert one_sided[0] / 1.08 - 1 == pytest.approx(0.0, abs=0.01)
    assert cloud_similarity(surface, T, cloud)[0] / 1.08 - 1 == pytest.approx(0.0, abs=0.01)


def test_size_correction_is_applied_only_to_a_plausible_fit_after_icp():
    conf = {"size_correction": True, "size_correction_max": 0.5}
    sim = (1.08, np.eye(3), np.zeros(3))
    assert size_correction(sim, True, conf)["applied"]
    assert "no ICP" in size_correction(sim, False, conf)["reason"]
    assert "beyond" in size_correction((1.7, np.eye(3), np.zeros(3)), True, conf)["reason"]
    assert "too few" in size_correction(None, True, conf)["reason"]
    off = size_correction(sim, True, {**conf, "size_correction": False})
    assert not off["applied"] and off["ratio"] == 1.08
    assert "refine_pose.size_correction" in off["reason"]
