"""Known-answer tests for the BOP pose metrics and burial errors in poseidon.evaluate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

from poseidon.aggregate import measures
from poseidon.evaluate import bop as ev
from poseidon.geometry.symmetry import symmetry_transforms
from poseidon.geometry.transforms import apply, invert, make_T


def rot(axis, angle):
    """Rotation matrix of ``angle`` radians about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    A = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * A + (1 - np.cos(angle)) * A @ A


K = np.array([[500.0, 0.0, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]])
IDENTITY = [np.eye(4)]
# Square prism: 4-fold symmetric about z, side 2a = 0.4 m, height 0.6 m.
A_HALF = 0.2
PRISM = np.array(
    [[sx, sy, sz] for sx in (-A_HALF, A_HALF) for sy in (-A_HALF, A_HALF) for sz in (-0.3, 0.3)]
)
R_GT = rot([0.3, -1.0, 0.2], 0.7)
T_GT = np.array([0.1, -0.2, 3.0])


def cylinder(radius=0.3, half_height=0.45, n=40):
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.123
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)], axis=1)
    return np.concatenate([ring + [0, 0, -half_height], ring + [0, 0, half_height]])


Z_CONTINUOUS = {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": [0, 0, 0]}]}


def z_rot(angle):
    return make_T(rot([0, 0, 1], angle), np.zeros(3)).ravel().tolist()


# --- MSSD / MSPD / re / te ---------------------------------------------------------------


def test_identity_pose_has_zero_errors():
    assert ev.mssd(R_GT, T_GT, R_GT, T_GT, PRISM, IDENTITY) == 0.0
    assert ev.mspd(R_GT, T_GT, R_GT, T_GT, K, PRISM, IDENTITY) == 0.0
    assert ev.re(R_GT, R_GT) == pytest.approx(0.0, abs=1e-7)
    assert ev.te(T_GT, T_GT) == 0.0


def test_four_fold_symmetry_gives_zero_and_identity_only_does_not():
    syms = symmetry_transforms({"symmetries_discrete": [z_rot(k * np.pi / 2) for k in (1, 2, 3)]})
    assert len(syms) == 4
    np.testing.assert_allclose(syms[0], np.eye(4), atol=1e-15)
    R_est = R_GT @ rot([0, 0, 1], np.pi / 2)
    assert ev.mssd(R_est, T_GT, R_GT, T_GT, PRISM, syms) == pytest.approx(0.0, abs=1e-12)
    assert ev.mspd(R_est, T_GT, R_GT, T_GT, K, PRISM, syms) == pytest.approx(0.0, abs=1e-9)
    # Without the symmetry each corner moves along a quarter-circle chord: 2a.
    assert ev.mssd(R_est, T_GT, R_GT, T_GT, PRISM, IDENTITY) == pytest.approx(2 * A_HALF)


def test_continuous_symmetry_discretised():
    syms = symmetry_transforms(Z_CONTINUOUS, max_step_rad=2 * ev.BOP_MAX_SYM_DISC_STEP)
    n = len(syms)
    assert n == 315  # ceil(pi / 0.01), BOP's discretisation
    pts = cylinder(radius=0.3)
    step = 2 * np.pi / n
    # A multiple of the step is an exact symmetry.
    R_est = R_GT @ rot([0, 0, 1], 37 * step)
    assert ev.mssd(R_est, T_GT, R_GT, T_GT, pts, syms) == pytest.approx(0.0, abs=1e-12)
    assert ev.mspd(R_est, T_GT, R_GT, T_GT, K, pts, syms) == pytest.approx(0.0, abs=1e-8)
    # Any other angle: the residual is the chord of the distance to the nearest step.
    theta = 1.2345
    resid = abs(theta - round(theta / step) * step)
    R_est = R_GT @ rot([0, 0, 1], theta)
    expected = 2 * 0.3 * np.sin(resid / 2)
    assert ev.mssd(R_est, T_GT, R_GT, T_GT, pts, syms) == pytest.approx(expected, rel=1e-9)
    assert expected < 0.01 * 0.3 * 2  # well inside BOP's 1 %-of-diameter bound


def test_symmetry_about_offset_axis_and_combined_flip():
    # Cylinder whose axis is the line x=0.5, y=0 (parallel to z).
    offset = np.array([0.5, 0.0, 0.0])
    pts = cylinder() + offset
    syms = symmetry_transforms(
        {"symmetries_continuous": [{"axis": [0, 0, 1], "offset": offset.tolist()}]}, n_continuous=8
    )
    R_est = R_GT @ rot([0, 0, 1], 3 * np.pi / 4)
    t_est = T_GT + R_GT @ (offset - rot([0, 0, 1], 3 * np.pi / 4) @ offset)
    assert ev.mssd(R_est, t_est, R_GT, T_GT, pts, syms) == pytest.approx(0.0, abs=1e-12)
    # Barrel: rotations about z combined with an end-over-end flip about x.
    flip = make_T(rot([1, 0, 0], np.pi), np.zeros(3))
    rings = symmetry_transforms(Z_CONTINUOUS, n_continuous=40)
    both = symmetry_transforms({**Z_CONTINUOUS, "symmetries_discrete": [flip]}, n_continuous=40)
    assert len(both) == 80
    pts = cylinder(n=40)
    R_est = R_GT @ rot([1, 0, 0], np.pi) @ rot([0, 0, 1], 2 * np.pi * 5 / 40)
    assert ev.mssd(R_est, T_GT, R_GT, T_GT, pts, both) == pytest.approx(0.0, abs=1e-12)
    assert ev.mssd(R_est, T_GT, R_GT, T_GT, pts, rings) > 0.5


def test_translation_offset_gives_mssd_exactly_its_length():
    d = np.array([0.03, -0.04, 0.12])
    assert ev.mssd(R_GT, T_GT + d, R_GT, T_GT, PRISM, IDENTITY) == pytest.approx(0.13, abs=1e-14)
    assert ev.te(T_GT + d, T_GT) == pytest.approx(0.13, abs=1e-14)


def test_fronto_parallel_shift_gives_exact_pixel_shift():
    plane = np.array([[x, y, 0.0] for x in (-0.3, 0.0, 0.3) for y in (-0.2, 0.2)])
    z, dx, dy = 2.5, 0.05, -0.02
    err = ev.mspd(np.eye(3), [dx, dy, z], np.eye(3), [0, 0, z], K, plane, IDENTITY)
    assert err == pytest.approx(np.hypot(500.0 * dx / z, 480.0 * dy / z), rel=1e-12)


def test_rotation_error_in_radians():
    assert ev.re(R_GT @ rot([1, 2, 3], 0.3), R_GT) == pytest.approx(0.3, abs=1e-12)
    assert ev.re(rot([0, 1, 0], np.pi), np.eye(3)) == pytest.approx(np.pi, abs=1e-7)


def test_empty_symmetries_rejected():
    with pytest.raises(ValueError):
        ev.mssd(R_GT, T_GT, R_GT, T_GT, PRISM, [])


# --- Thresholds, recall and average recall ---------------------------------------------


def test_bop_threshold_values():
    np.testing.assert_array_equal(
        ev.VSD_TAU_FRACTIONS, [0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5]
    )
    np.testing.assert_array_equal(ev.VSD_THETAS, ev.VSD_TAU_FRACTIONS)
    assert ev.VSD_DELTA == 0.015
    np.testing.assert_allclose(ev.vsd_taus(2.0), np.arange(1, 11) * 0.1)
    np.testing.assert_allclose(ev.mssd_thresholds(0.8), np.arange(1, 11) * 0.04)
    np.testing.assert_array_equal(ev.mspd_thresholds(640), np.arange(5, 51, 5))
    np.testing.assert_array_equal(ev.mspd_thresholds(1280), np.arange(10, 101, 10))
    np.testing.assert_array_equal(ev.mspd_thresholds(1920), np.arange(15, 151, 15))


def test_zero_errors_give_recall_one_everywhere():
    np.testing.assert_array_equal(ev.recall([0.0, 0.0], ev.mssd_thresholds(1.0)), np.ones(10))
    assert ev.ar_mssd([0.0, 0.0, 0.0], 1.0) == 1.0
    assert ev.ar_mspd([0.0], 640) == 1.0
    assert ev.ar_vsd(np.zeros((3, 10))) == 1.0


def test_recall_steps_at_the_error():
    diameter = 1.7
    errors = np.full(4, 0.12 * diameter)
    r = ev.recall(errors, ev.mssd_thresholds(diameter))
    np.testing.assert_array_equal(r, [0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    assert ev.ar_mssd(errors, diameter) == pytest.approx(0.8, abs=1e-15)
    # A threshold equal to the error is not passed (BOP: correct if e < theta).
    np.testing.assert_array_equal(ev.recall([0.5], [0.4, 0.5, 0.6]), [0, 0, 1])


def test_mixed_instances_and_missing_estimates():
    diameter = 1.0
    errors = [0.01, 0.12, 0.6, np.nan, np.inf]  # last two: no estimate
    r = ev.recall(errors, ev.mssd_thresholds(diameter))
    np.testing.assert_allclose(r, [0.2, 0.2] + [0.4] * 8)
    assert ev.ar_mssd(errors, diameter) == pytest.approx((0.4 + 3.2) / 10)


def test_mspd_thresholds_scale_with_width():
    errors_px = [12.0]
    assert ev.ar_mspd(errors_px, 640) == pytest.approx(0.8)  # passes 15..50
    assert ev.ar_mspd(errors_px, 1280) == pytest.approx(0.9)  # passes 20..100
    assert ev.ar_mspd(errors_px, 320) == pytest.approx(0.6)  # passes 12.5..25 not 10


def test_ar_vsd_averages_over_taus_and_thetas():
    # Instance 0 correct for every theta at every tau; instance 1 has error 0.22 at every tau
    # (passes thetas 0.25..0.5 = 6 of 10); instance 2 is missing.
    e = np.stack([np.zeros(10), np.full(10, 0.22), np.full(10, np.nan)])
    assert ev.ar_vsd(e) == pytest.approx((1.0 + 0.6 + 0.0) / 3)
    # Errors that differ per tau: first 5 taus error 1.0 (never correct), last 5 zero.
    e = np.concatenate([np.ones(5), np.zeros(5)])[None, :]
    assert ev.ar_vsd(e) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        ev.ar_vsd(np.zeros(10))
    with pytest.raises(ValueError):
        ev.recall([], [0.1])


# --- VSD on synthetic depth maps --------------------------------------------------------

# Huge focal length: distance maps equal depth maps to ~1e-10 relative.
K_FAR = np.array([[1e6, 0.0, 10.0], [0.0, 1e6, 10.0], [0.0, 0.0, 1.0]])
TAUS = [0.05, 0.2]


def block(rows, cols, value, shape=(20, 20)):
    d = np.zeros(shape)
    d[rows, cols] = value
    return d


def test_depth_to_distance_matches_ray_length():
    Kd = np.array([[100.0, 0, 0], [0, 100.0, 0], [0, 0, 1]])
    depth = np.zeros((50, 40))
    depth[40, 30] = 2.0
    dist = ev.depth_to_distance(depth, Kd)
    assert dist[40, 30] == pytest.approx(2.0 * np.sqrt(1 + 0.3**2 + 0.4**2), rel=1e-14)
    assert np.count_nonzero(dist) == 1


def test_vsd_identity_is_zero():
    d = block(slice(5, 15), slice(5, 15), 2.0)
    assert ev.vsd(d, d, d, K_FAR, 0.015, TAUS) == [0.0, 0.0]
    assert ev.vsd(d, d, np.zeros_like(d), K_FAR, 0.015, TAUS) == [0.0, 0.0]


def test_vsd_known_fraction_of_depth_mismatch():
    gt = block(slice(5, 15), slice(5, 15), 2.0)  # 100 px
    est = gt.copy()
    est[5:8, 5:15] += 0.1  # 30 px are 10 cm behind (still covered: visible via gt mask)
    err = ev.vsd(est, gt, gt, K_FAR, 0.015, TAUS)
    assert err == pytest.approx([0.30, 0.0], abs=1e-12)
    tl = ev.vsd(est, gt, gt, K_FAR, 0.015, TAUS, cost_type="tlinear")
    assert tl == pytest.approx([0.30, 0.30 * 0.1 / 0.2], abs=1e-8)


def test_vsd_known_fraction_of_shifted_silhouette():
    gt = block(slice(5, 15), slice(5, 15), 2.0)  # 100 px
    est = block(slice(5, 15), slice(10, 20), 2.0)  # 100 px, 50 px shared
    # Test depth = gt only: est-only pixels have no measurement, so they are visible.
    err = ev.vsd(est, gt, gt, K_FAR, 0.015, TAUS)
    assert err == pytest.approx([100 / 150, 100 / 150], abs=1e-12)
    # If the scene shows a surface in front of the est-only pixels, they are hidden.
    scene = gt.copy()
    scene[5:15, 15:20] = 1.0
    err = ev.vsd(est, gt, scene, K_FAR, 0.015, TAUS)
    assert err == pytest.approx([50 / 100, 50 / 100], abs=1e-12)


def test_vsd_occluded_gt_pixels_are_ignored():
    gt = block(slice(5, 15), slice(5, 15), 2.0)
    scene = gt.copy()
    scene[5:10, 5:15] = 1.0  # an occluder hides the top half of the object
    est = gt.copy()
    est[5:10, 5:15] = 3.0  # wrong, but only where nothing can be seen
    est[10:12, 5:15] = 2.5  # wrong where visible: 20 of the 50 visible px
    err = ev.vsd(est, gt, scene, K_FAR, 0.015, TAUS)
    assert err == pytest.approx([20 / 50, 20 / 50], abs=1e-12)


def test_vsd_within_delta_is_visible_and_empty_union_is_one():
    gt = block(slice(5, 15), slice(5, 15), 2.0)
    scene = gt - 0.01  # measurement 1 cm in front of the model: within delta, visible
    assert ev.vsd(gt, gt, scene, K_FAR, 0.015, TAUS) == [0.0, 0.0]
    scene = gt - 0.02  # 2 cm in front: beyond delta, nothing visible at all
    assert ev.vsd(gt, gt, scene, K_FAR, 0.015, TAUS) == [1.0, 1.0]
    with pytest.raises(ValueError):
        ev.vsd(gt, gt[:5], gt, K_FAR, 0.015, TAUS)


# --- VSD from rendered poses (fake ray-casting renderer) --------------------------------


class RayCastRenderer:
    """Z-buffer by casting one ray per pixel centre against every triangle (no culling)."""

    def __init__(self, width, height):
        self.width, self.height = width, height

    def render(self, meshes, poses, K, **_):
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(u.shape)], -1)
        rays = rays.reshape(-1, 3)
        zbuf = np.full(len(rays), np.inf)
        owner = np.full(len(rays), -1)
        for i, (mesh, T) in enumerate(zip(meshes, poses, strict=True)):
            tri = apply(T, mesh.vertices)[mesh.faces]  # (F, 3, 3)
            e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
            p = np.cross(rays[:, None], e2[None])  # (P, F, 3)
            det = np.einsum("pfk,fk->pf", p, e1)
            ok = np.abs(det) > 1e-12
            inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
            s = -tri[:, 0]
            bu = np.einsum("pfk,fk->pf", p, s) * inv
            q = np.cross(s, e1)
            bv = np.einsum("pk,fk->pf", rays, q) * inv
            z = np.einsum("fk,fk->f", e2, q)[None] * inv  # ray z = 1, so t is z-depth
            hit = ok & (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (z > 0)
            z = np.where(hit, z, np.inf).min(axis=1)
            closer = z < zbuf
            zbuf[closer], owner[closer] = z[closer], i
        depth = np.where(np.isfinite(zbuf), zbuf, 0.0).reshape(self.height, self.width)
        masks = [(owner == i).reshape(self.height, self.width) for i in range(len(meshes))]
        color = np.zeros((self.height, self.width, 3), np.uint8)
        return SimpleNamespace(color=color, depth=depth.astype(np.float32), masks=masks)


W, H = 96, 72
K_R = np.array([[80.0, 0.0, 47.5], [0.0, 80.0, 35.5], [0.0, 0.0, 1.0]])
CUBE = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
DIAM = float(np.sqrt(3.0))
# Camera 3 m above the floor looking straight down (camera y = -floor y).
T_FLOOR2CAM = invert(make_T(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 3.0]))


def test_vsd_from_poses_identity_is_zero():
    T_gt = T_FLOOR2CAM @ make_T(np.eye(3), [0.0, 0.0, -0.3])
    r = RayCastRenderer(W, H)
    assert ev.vsd_from_poses(r, CUBE, T_gt, T_gt, K_R, W, H, DIAM, T_FLOOR2CAM) == [0.0] * 10
    assert ev.vsd_from_poses(r, CUBE, T_gt, T_gt, K_R, W, H, DIAM) == [0.0] * 10


def test_vsd_from_poses_floor_hides_buried_estimate():
    r = RayCastRenderer(W, H)
    # gt: unit cube with its top 0.2 m above the floor; est: shifted 0.5 m sideways and
    # 0.22 m down, so its top is 2 cm under the sediment (hidden where it leaves the gt).
    T_gt = T_FLOOR2CAM @ make_T(np.eye(3), [0.0, 0.0, -0.3])
    T_est = T_FLOOR2CAM @ make_T(np.eye(3), [0.5, 0.0, -0.52])
    a = r.render([CUBE], [T_gt], K_R).depth > 0
    b = r.render([CUBE], [T_est], K_R).depth > 0
    n_a, n_ab, n_union = a.sum(), (a & b).sum(), (a | b).sum()
    assert 0 < n_ab < n_a and n_union > n_a
    # In the overlap the est is 0.22-0.23 m farther: wrong for taus 0.087 and 0.173,
    # right from 0.26 on.
    with_floor = ev.vsd_from_poses(r, CUBE, T_est, T_gt, K_R, W, H, DIAM, T_FLOOR2CAM)
    expected = [1.0, 1.0] + [(n_a - n_ab) / n_a] * 8
    assert with_floor == pytest.approx(expected, abs=1e-12)
    no_floor = ev.vsd_from_poses(r, CUBE, T_est, T_gt, K_R, W, H, DIAM)
    expected = [1.0, 1.0] + [(n_union - n_ab) / n_union] * 8
    assert no_floor == pytest.approx(expected, abs=1e-12)


def test_vsd_from_poses_checks_render_size():
    T_gt = T_FLOOR2CAM @ make_T(np.eye(3), [0.0, 0.0, -0.3])
    with pytest.raises(ValueError):
        ev.vsd_from_poses(RayCastRenderer(W, H), CUBE, T_gt, T_gt, K_R, 64, 48, DIAM)


# --- Burial ----------------------------------------------------------------------------

UNIT_CUBE = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])


def test_burial_of_upright_cube():
    T = make_T(np.eye(3), [3.0, -1.0, 0.2])
    assert measures.burial_depth(UNIT_CUBE, T) == pytest.approx(0.3, abs=1e-15)
    assert measures.oriented_height(UNIT_CUBE, T) == pytest.approx(1.0, abs=1e-15)
    assert measures.burial_ratio(UNIT_CUBE, T) == pytest.approx(0.3, abs=1e-15)
    lifted = make_T(np.eye(3), [0.0, 0.0, 0.75])
    assert measures.burial_depth(UNIT_CUBE, lifted) == 0.0
    assert measures.burial_ratio(UNIT_CUBE, lifted) == 0.0
    sunk = make_T(np.eye(3), [0.0, 0.0, -2.0])
    assert measures.burial_depth(UNIT_CUBE, sunk) == pytest.approx(2.5)
    assert measures.burial_ratio(UNIT_CUBE, sunk) == pytest.approx(2.5)


def test_burial_of_tilted_cube():
    # 45 deg about x: the lowest edge is sqrt(2)/2 below the centre, height sqrt(2).
    T = make_T(rot([1, 0, 0], np.pi / 4), [0.0, 0.0, 0.2])
    depth = np.sqrt(2) / 2 - 0.2
    assert measures.burial_depth(UNIT_CUBE, T) == pytest.approx(depth, abs=1e-14)
    assert measures.oriented_height(UNIT_CUBE, T) == pytest.approx(np.sqrt(2), abs=1e-14)
    assert measures.burial_ratio(UNIT_CUBE, T) == pytest.approx(depth / np.sqrt(2), abs=1e-14)
    # Corner down (rotation taking the body diagonal to z): height = diagonal sqrt(3).
    d = np.array([1.0, 1.0, 1.0]) / np.sqrt(3)
    R = rot(np.cross(d, [0, 0, 1]), np.arccos(d[2]))
    T = make_T(R, [0.0, 0.0, 0.5])
    assert measures.oriented_height(UNIT_CUBE, T) == pytest.approx(np.sqrt(3), abs=1e-14)
    assert measures.burial_depth(UNIT_CUBE, T) == pytest.approx(np.sqrt(3) / 2 - 0.5, abs=1e-14)


def test_burial_errors():
    e = ev.burial_errors(0.30, 0.40, 0.6, 0.8)
    assert e.depth_error == pytest.approx(0.10, abs=1e-15)
    assert e.ratio_error == pytest.approx(0.0, abs=1e-15)  # both half buried
    depth_err, ratio_err = ev.burial_errors(0.2, 0.5, 1.0, 1.25)
    assert depth_err == pytest.approx(0.3)
    assert ratio_err == pytest.approx(0.2)
    arr = ev.burial_errors(np.array([0.1, 0.4]), np.array([0.2, 0.2]), 1.0, np.array([1.0, 0.5]))
    np.testing.assert_allclose(arr.depth_error, [0.1, 0.2])
    np.testing.assert_allclose(arr.ratio_error, [0.1, 0.0])
