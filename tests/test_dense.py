"""Dense reconstruction: rectification geometry, backend choice, and the CPU backend's cloud
scored against the true surfaces of a synthetic clip."""

from __future__ import annotations

import dataclasses
import shutil
import warnings

import cv2
import numpy as np
import pycolmap
import pytest
from scipy.spatial import cKDTree

from conftest import sfm_undistort
from poseidon.core.io import read_json
from poseidon.core.ply import read_ply
from poseidon.geometry.align import align_cameras, apply_sim3
from poseidon.geometry.distance import surface_distance
from poseidon.geometry.render import Renderer
from poseidon.geometry.transforms import invert
from poseidon.inputs.cad import load_registry
from poseidon.reconstruct import dense
from poseidon.reconstruct.mvs.base import SparseModel, SparseView
from poseidon.reconstruct.mvs.cpu import (
    CpuMvs,
    depth_normals,
    fuse,
    merge_depths,
    pair_depth,
    trim_near_side,
    valid_median,
)
from poseidon.reconstruct.mvs.rectify import Rectified
from poseidon.reconstruct.preprocess import preprocess_images
from poseidon.reconstruct.segment_cloud import depth_points, load_views
from poseidon.synth import build_scene, generate_dive, plan_dive

SEED, N_FRAMES, W, H = 5, 24, 480, 270
CLIP = slice(5, 17)


def look(center, target) -> SparseView:
    """A 640x480 view at ``center`` looking at ``target`` (world z up)."""
    z = np.asarray(target, float) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
    return SparseView("v", K, R, -R @ center, 640, 480, np.zeros(0, np.int64))


def test_rectified_pair_aligns_rows_and_gives_back_depth():
    a = look(np.array([0.0, -3.0, 2.0]), [0, 0, 0])
    b = look(np.array([0.4, -2.9, 2.1]), [0.1, 0, 0])
    rect = Rectified(a, b, 4.0)
    assert rect.ok
    X = np.random.default_rng(0).uniform(-0.5, 0.5, (50, 3))
    rows = []
    for key, v in (("a", a), ("b", b)):
        uv = (X @ v.R.T + v.t) @ v.K.T
        q = (uv / uv[:, 2:]) @ rect.homography(key).T
        rows.append(q[:, :2] / q[:, 2:])
    np.testing.assert_allclose(rows[0][:, 1], rows[1][:, 1], atol=1e-6)
    np.testing.assert_allclose(rows[0][:, 0] - rows[1][:, 0], rect.disparity(X), atol=1e-6)
    z_rect = rect.f * rect.baseline / (rect.disparity(X) - (rect.cx["a"] - rect.cx["b"]))
    np.testing.assert_allclose(z_rect, (X - a.center) @ rect.R[2], rtol=1e-9)


PLANE_Z, TEX_PX_PER_M = 3.0, 400.0


def plane_view(center, width=320, height=240, hfov_deg=100.0) -> SparseView:
    """A view at ``center`` looking along +z (world) at the textured plane z = PLANE_Z."""
    f = 0.5 * width / np.tan(np.deg2rad(hfov_deg) / 2)
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1]])
    center = np.asarray(center, float)
    return SparseView("v", K, np.eye(3), -center, width, height, np.zeros(0, np.int64))


def plane_image(view: SparseView, texture: np.ndarray) -> np.ndarray:
    """What ``view`` sees of the plane z = PLANE_Z textured with ``texture`` (centred on the
    optical axis of the origin, TEX_PX_PER_M pixels per meter): a plane-induced homography."""
    half = texture.shape[0] / 2
    tex_to_plane = np.array(
        [[1 / TEX_PX_PER_M, 0, -half / TEX_PX_PER_M], [0, 1 / TEX_PX_PER_M, -half / TEX_PX_PER_M],
         [0, 0, 1]]
    )  # fmt: skip
    M = np.column_stack([view.R[:, 0], view.R[:, 1], PLANE_Z * view.R[:, 2] + view.t])
    H = view.K @ M @ tex_to_plane
    return cv2.warpPerspective(texture, H, (view.width, view.height), flags=cv2.INTER_LINEAR)


def plane_points(half_x: float, half_y: float) -> np.ndarray:
    """Sparse points on the plane, a grid over [-half_x, half_x] x [-half_y, half_y]."""
    x, y = np.meshgrid(np.linspace(-half_x, half_x, 11), np.linspace(-half_y, half_y, 9))
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, PLANE_Z)])


@pytest.fixture(scope="module")
def texture():
    """10 x 10 m of noise in 4 cm cells, smooth enough not to alias in a 100 degree view."""
    noise = np.random.default_rng(3).integers(0, 256, (250, 250), dtype=np.uint8)
    return cv2.resize(noise, (4000, 4000), interpolation=cv2.INTER_CUBIC)


def test_rectified_pair_keeps_only_the_rows_both_views_see(texture):
    """View b pitched 12 degrees down against a: their rectified spans are offset by a fifth of
    a frame. Every kept rectified row holds pixels of both views (no SGM work on rows without a
    match), and the rows both see are all kept: the depth map covers a's part of the plane
    that b sees and is the plane's."""
    a = plane_view([0.0, 0.0, 0.0], hfov_deg=60.0)
    b = plane_view([0.3, 0.0, 0.0], hfov_deg=60.0)
    c, s_ = np.cos(np.deg2rad(12.0)), np.sin(np.deg2rad(12.0))
    R = np.array([[1.0, 0, 0], [0, c, -s_], [0, s_, c]])
    b = SparseView("v", b.K, R, -R @ np.array([0.3, 0.0, 0.0]), b.width, b.height, b.point_idx)
    rect = Rectified(a, b, 4.0)
    assert rect.ok, rect.why
    seen = {}
    for key, v in (("a", a), ("b", b)):
        ones = np.full((v.height, v.width), 255, np.uint8)
        seen[key] = cv2.warpPerspective(ones, rect.homography(key), rect.size[key]) > 0
    rows_a, rows_b = seen["a"].any(axis=1), seen["b"].any(axis=1)
    assert len(rows_a) == len(rows_b)
    assert rows_a.all() and rows_b.all()
    # b's frame in a's pixels: a's rows that b sees, about 240 - 500 tan(12 deg) of 240.
    f = a.K[0, 0]
    expected = a.height - f * np.tan(np.deg2rad(12.0))
    assert abs(len(rows_a) - expected) < 0.1 * a.height, (len(rows_a), expected)
    xyz = plane_points(0.6, 0.5)
    depth = pair_depth(
        rect, plane_image(a, texture), plane_image(b, texture), xyz, CpuMvs.default_conf
    )
    valid = depth > 0
    assert valid.mean() > 0.4, valid.mean()
    assert np.median(np.abs(depth[valid] - PLANE_Z)) < 0.01 * PLANE_Z


def test_wide_angle_pair_with_corner_rays_facing_away_is_cropped_and_matched(texture):
    """100 degree views moving sideways and forward: rectified as a whole their corner rays
    lie 80 degrees off the rectified axis, so the pair is cropped to what both see; its rows
    still align and its depth map is the plane's."""
    a, b = plane_view([0.0, 0.0, 0.0]), plane_view([0.3, 0.0, 0.15])
    xyz = plane_points(3.0, 2.2)  # what both see
    assert Rectified(a, b, 4.0)._bounds(a) is None  # a corner ray points away
    rect = Rectified(a, b, 4.0, xyz)
    assert rect.ok, rect.why
    assert all(np.isfinite(rect.cx[k]) and rect.size[k][0] > 0 for k in ("a", "b"))
    rows = []
    for key, v in (("a", a), ("b", b)):
        uv = (xyz @ v.R.T + v.t) @ v.K.T
        q = (uv / uv[:, 2:]) @ rect.homography(key).T
        rows.append(q[:, :2] / q[:, 2:])
    np.testing.assert_allclose(rows[0][:, 1], rows[1][:, 1], atol=1e-6)
    conf = CpuMvs.default_conf
    depth = pair_depth(rect, plane_image(a, texture), plane_image(b, texture), xyz, conf)
    valid = depth > 0
    assert valid.mean() > 0.4, valid.mean()
    assert np.median(np.abs(depth[valid] - PLANE_Z)) < 0.01 * PLANE_Z


def test_dense_skips_a_pair_it_cannot_rectify_and_takes_the_next_partner(texture, capsys):
    """The best-ranked partner moved along the optical axis (no rectification exists); the
    view's depth map comes from the next one, and the skip is logged and recorded."""
    views = [
        plane_view([0.0, 0.0, 0.0], hfov_deg=60),
        plane_view([0.0, 0.0, 0.5], hfov_deg=60),
        plane_view([0.35, 0.0, 0.0], hfov_deg=60),
    ]
    xyz = plane_points(1.5, 1.1)
    for i, v in enumerate(views):
        views[i] = SparseView(f"{i:06d}.png", v.K, v.R, v.t, v.width, v.height, np.arange(len(xyz)))
    model = SparseModel(views, xyz)
    greys = [plane_image(v, texture) for v in views]
    backend = CpuMvs({"pairs_per_view": 1})
    depth, n_pairs, skipped = backend.view_depth(0, model, [1, 2], greys)
    assert "pair 000000.png - 000001.png skipped: the views look along their baseline" in (
        capsys.readouterr().err
    )
    assert skipped == [["000000.png", "000001.png", "the views look along their baseline"]]
    assert n_pairs == 1
    valid = depth > 0
    assert valid.mean() > 0.5, valid.mean()
    assert np.median(np.abs(depth[valid] - PLANE_Z)) < 0.01 * PLANE_Z
    assert not backend.view_depth(0, model, [1], greys)[0].any()  # nothing else: no depth


def test_depth_normals_of_a_tilted_floor_face_the_camera_across_holes():
    """The floor z = 0.3 x (normal 17 degrees off vertical) seen from above: its whole depth
    map gives the floor's normal at the sampled pixels; with a third of the map missing the
    box smoothing averages uneven neighbourhoods, a few degrees off, still facing up."""
    view = look(np.array([0.2, -1.5, 3.0]), [0.0, 0.0, 0.0])
    v, u = np.mgrid[0 : view.height, 0 : view.width].astype(float)
    rays = np.stack([(u - view.K[0, 2]) / view.K[0, 0], (v - view.K[1, 2]) / view.K[1, 1]], -1)
    d_world = np.einsum("hwj,jk->hwk", np.dstack([rays, np.ones_like(u)]), view.R)
    normal = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    full = (-(view.center @ normal) / (d_world @ normal)).astype(np.float32)  # camera z
    rng = np.random.default_rng(1)
    ij = np.column_stack([rng.integers(10, 630, 2000), rng.integers(10, 470, 2000)])

    def angles(depth):
        keep = ij[depth[ij[:, 1], ij[:, 0]] > 0]
        n = depth_normals(view, depth, keep)
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9)
        return np.degrees(np.arccos(np.clip(n @ normal, -1.0, 1.0)))

    assert angles(full).max() < 0.01
    holed = full.copy()
    holed[rng.random(full.shape) < 0.33] = 0.0
    off = angles(holed)
    assert np.median(off) < 4.0 and off.max() < 15.0, (np.median(off), off.max())


def test_pair_depths_merge_by_majority_around_their_median():
    """Four pairs: one outlier is dropped and the rest averaged; two that disagree give
    nothing; a pixel only one pair saw keeps that depth; none saw it: 0."""
    maps = np.zeros((4, 1, 4), np.float32)
    maps[:, 0, 0] = [2.00, 2.01, 1.99, 2.50]
    maps[:2, 0, 1] = [2.0, 2.3]
    maps[2, 0, 2] = 3.0
    merged = merge_depths(list(maps), tol=0.01)
    np.testing.assert_allclose(merged[0], [2.0, 0.0, 3.0, 0.0], atol=1e-6)


def plinth_depth(view: SparseView, top=0.5, half=0.4) -> np.ndarray:
    """Depth map of a floor (z = 0) with a square plinth top (z = ``top``, |x|, |y| < ``half``)."""
    u, v = np.meshgrid(np.arange(view.width), np.arange(view.height))
    rays = np.stack([(u - view.K[0, 2]) / view.K[0, 0], (v - view.K[1, 2]) / view.K[1, 1]], -1)
    rays = np.concatenate([rays, np.ones(u.shape + (1,))], -1) @ view.R  # world, per unit z
    c = view.center
    depth = -c[2] / rays[..., 2]
    z_top = (top - c[2]) / rays[..., 2]
    hit = c[:2] + z_top[..., None] * rays[..., :2]
    on_top = (np.abs(hit) < half).all(-1) & (z_top > 0)
    return np.where(on_top, z_top, depth).astype(np.float32)


def test_fusion_drops_the_object_depth_bled_onto_the_background_beside_it():
    """Block matching bleeds the depth of a near surface onto the background beside its
    outline by about half its window. Nine views of a plinth on a floor, each depth map with
    the plinth grown by 4 px: fused as they are, the cloud holds points in the air beside the
    plinth (the other views bled the same way and agree with them); with the near side of
    every depth edge trimmed by 6 px (``edge_trim_px``), those are gone and both surfaces
    stay covered (the floor loses some of its far part too, where its depth grows by more than
    ``edge_jump`` within 6 px)."""
    views = [
        look(np.array([3.0 * np.cos(a), 3.0 * np.sin(a), 2.0]), [0.0, 0.0, 0.2])
        for a in np.linspace(-0.6, 0.6, 9)
    ]
    views = [dataclasses.replace(v, name=f"{i:02d}.png") for i, v in enumerate(views)]
    true = [plinth_depth(v) for v in views]
    grown = [cv2.erode(d, np.ones((9, 9), np.uint8)) for d in true]
    bled = [np.where(g < 0.95 * d, g, d) for g, d in zip(grown, true, strict=True)]
    colors = [np.zeros(d.shape + (3,), np.uint8) for d in true]
    near = {i: [j for j in range(len(views)) if j != i] for i in range(len(views))}
    conf = CpuMvs.default_conf

    def shares(depths):
        pts = fuse(views, depths, colors, near, conf).points
        on_floor = np.abs(pts[:, 2]) < 0.01
        on_top = (np.abs(pts[:, 2] - 0.5) < 0.01) & (np.abs(pts[:, :2]) < 0.41).all(1)
        return np.mean(~on_floor & ~on_top), on_top.sum(), on_floor.sum()

    air_as_is, _, _ = shares(bled)
    _, top_true, floor_true = shares(true)
    trimmed = [trim_near_side(d, 6, conf["edge_jump"]) for d in bled]
    air, top, floor = shares(trimmed)
    assert air_as_is > 0.03, air_as_is
    assert air < 0.2 * air_as_is, (air, air_as_is)
    assert top > 0.8 * top_true and floor > 0.8 * floor_true, (top, top_true, floor, floor_true)


def test_backend_choice():
    assert dense.pick_backend("cpu") is CpuMvs
    if not pycolmap.has_cuda:
        assert dense.pick_backend("auto") is CpuMvs
        with pytest.raises(RuntimeError, match="CUDA"):
            dense.pick_backend("patchmatch")
    with pytest.raises(ValueError, match="dense.backend"):
        dense.pick_backend("openmvs")
    with pytest.raises(ValueError, match="unknown setting"):
        dense.load_backend({"backend": "cpu", "cpu": {"windw": 3}})


@pytest.fixture(scope="module")
def reconstruction(tmp_path_factory):
    """A 12-frame clip through sfm (the dive's true camera, to score dense alone) and dense."""
    root = tmp_path_factory.mktemp("dense")
    dive = generate_dive(
        root / "dive", SEED, n_objects=1, n_frames=N_FRAMES, width=W, height=H, lens="pinhole"
    )
    obj = next(p for p in dive.iterdir() if p.is_dir())
    frames = root / "frames"
    frames.mkdir()
    for path in sorted((obj / "frames").iterdir())[CLIP]:
        shutil.copy(path, frames / path.name)
    preprocess_images(frames, root / "images", dive / "overlay.png")
    gt = read_json(obj / "gt.json")
    K = np.array(gt["K"])
    camera = {"model": "PINHOLE", "params": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]}
    sfm_undistort(root, root / "images", camera)
    und = root / "undistorted"
    conf = {"backend": "auto", "num_threads": 2}
    dense.run(
        conf=conf,
        model=und / "sparse",
        images=und / "images",
        cameras=root / "cameras.json",
        cloud=root / "dense.ply",
        report=root / "dense.json",
    )
    return root, gt


@pytest.fixture(scope="module")
def truth(reconstruction):
    """Dense points in the true floor frame, the true meshes, the visible object surface."""
    root, gt = reconstruction
    spec = plan_dive(SEED, 1, "normal", N_FRAMES, W, H, lens="pinhole")[0]
    scene = build_scene(spec, load_registry()[spec.model])
    obj = scene.coat.copy().apply_transform(scene.T_obj2floor)
    views = load_views(root / "cameras.json")
    stems = sorted(views)
    T_cam2floor = {s: invert(np.array(gt["frames"][s]["T_floor2cam"])) for s in stems}
    est = np.array([views[s].T_cam2world for s in stems])
    true = np.array([T_cam2floor[s] for s in stems])
    s, R, t = align_cameras(est, true)
    cloud = read_ply(root / "dense.ply")
    K = np.array(gt["K"])
    samples = []
    with Renderer(W, H) as renderer:
        for stem in stems:
            f = gt["frames"][stem]
            out = renderer.render(
                [scene.floor.mesh, scene.coat],
                [np.array(f["T_floor2cam"]), np.array(f["T_obj2cam"])],
                K,
                color=False,
            )
            samples.append(depth_points(out.depth, K, T_cam2floor[stem], out.masks[1])[::5])
    distance = np.linalg.norm(true[:, :3, 3] - obj.centroid, axis=1).mean()
    return {
        "points": apply_sim3(s, R, t, cloud.points),
        "cloud": cloud,
        "meshes": [scene.floor.mesh, obj],
        "visible_object": np.concatenate(samples),
        "distance": distance,
        "sparse": read_json(root / "cameras.json")["n_points3D"],
    }


def test_dense_cloud_lies_on_the_true_surface(truth):
    d = surface_distance(truth["points"], truth["meshes"])
    assert len(d) >= 20 * truth["sparse"]
    assert np.median(d) < 0.01 * truth["distance"], np.median(d)
    assert np.percentile(d, 90) < 0.03 * truth["distance"], np.percentile(d, 90)


def test_dense_cloud_covers_the_visible_object(truth):
    nearest, _ = cKDTree(truth["points"]).query(truth["visible_object"])
    assert np.mean(nearest < 0.02) >= 0.7, np.mean(nearest < 0.02)


def test_dense_cloud_has_colours_and_normals_facing_the_cameras(truth, reconstruction):
    root, _ = reconstruction
    cloud = truth["cloud"]
    assert cloud.colors is not None and cloud.colors.std() > 1
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-3)
    views = load_views(root / "cameras.json")
    centre = np.mean([v.T_cam2world[:3, 3] for v in views.values()], axis=0)
    facing = np.sum(cloud.normals * (centre - cloud.points), axis=1) > 0
    assert facing.mean() > 0.9
    assert b"comment backend cpu" in (root / "dense.ply").read_bytes()[:300]


def test_valid_median_is_numpys_nanmedian_bit_for_bit():
    """Stacks of 1-5 depth maps with holes (every count of estimates per pixel, none
    included): the sort-based median equals np.nanmedian exactly, in float32."""
    rng = np.random.default_rng(4)
    for n_maps in range(1, 6):
        stack = rng.uniform(0.5, 9.0, (n_maps, 60, 70)).astype(np.float32)
        stack[rng.random(stack.shape) < 0.45] = 0.0
        valid = stack > 0
        n = valid.sum(axis=0)
        assert set(np.unique(n)) == set(range(n_maps + 1))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            want = np.nanmedian(np.where(valid, stack, np.nan), axis=0)
        got = valid_median(stack, valid, n)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got, want)


def test_fused_cloud_is_the_same_on_one_and_two_threads(reconstruction):
    """Depth maps and the fusion's neighbour checks run on threads; the points, their order
    and their colours must not depend on how many."""
    root, _ = reconstruction
    und = root / "undistorted"
    clouds = [
        CpuMvs({"num_threads": n}).reconstruct(und / "sparse", und / "images", root) for n in (1, 2)
    ]
    assert len(clouds[0].points) > 1000
    np.testing.assert_array_equal(clouds[0].points, clouds[1].points)
    np.testing.assert_array_equal(clouds[0].colors, clouds[1].colors)
