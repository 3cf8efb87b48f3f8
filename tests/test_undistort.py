"""Wide-angle, distorted lenses: the synthetic lens, sfm's self-calibration of it, and the
undistort stage (frames, masks and model through one pinhole camera), scored against the truth
of a 100 degree clip with strong barrel distortion."""

from __future__ import annotations

import shutil

import cv2
import numpy as np
import pycolmap
import pytest

from conftest import sfm_undistort
from poseidon.core.io import read_json
from poseidon.geometry.render import Renderer
from poseidon.inputs.cad import load_registry
from poseidon.reconstruct import colmap_camera, undistort
from poseidon.reconstruct.preprocess import preprocess_images
from poseidon.synth import build_scene, generate_dive, plan_dive
from poseidon.synth.lens import Lens, LensWarp, draw_lens, monotonic_k2

SEED, N_FRAMES, W, H = 3, 24, 960, 540
"""Seed 3's clip: a barrel seen through f = 0.46 x the width (HFOV 95 degrees), k1 = -0.28."""


def test_drawn_barrel_lenses_map_radius_monotonically():
    """Every lens the generator can draw keeps d r_d / d r >= 0.4 out to beyond the corners,
    so each frame pixel has one ray; the pinhole lens is the first generator's camera."""
    rng = np.random.default_rng(0)
    K0 = np.array([[500.0, 0, 240], [0, 500, 135], [0, 0, 1]])
    r = np.linspace(0.0, 3.0, 301)
    for _ in range(200):
        lens = draw_lens(rng, "rov", K0, W, H, (0.42, 1.1), (-0.3, 0.1))
        k1, k2 = lens.dist[:2]
        slope = 1 + 3 * k1 * r**2 + 5 * k2 * r**4
        assert slope.min() >= 0.4 - 1e-9, (k1, k2)
        assert 0.42 * W <= lens.K[0, 0] <= 1.1 * W
    assert monotonic_k2(-0.3) == pytest.approx(0.0675)
    pinhole = draw_lens(rng, "pinhole", K0, W, H, (0.42, 1.1), (-0.3, 0.1))
    np.testing.assert_array_equal(pinhole.K, K0)
    assert not pinhole.distorts


def test_lens_warp_puts_each_ray_where_opencv_projects_it():
    """Points on the canvas (a pinhole camera) land, after the warp, where OpenCV's forward
    model of the lens projects the same rays (the warp inverts that model by iteration)."""
    K = np.array([[220.0, 0, 238.0], [0, 220.0, 135.0], [0, 0, 1]])
    lens = Lens(K, np.array([-0.284, 0.079, 0.0, 0.0]), 480, 270)
    warp = LensWarp(lens)
    assert warp.size[0] > 1.3 * 480 and warp.size[1] > 1.1 * 270  # barrel: the frame sees more
    frame_px = np.array([[5.0, 4.0], [470.0, 260.0], [240.0, 135.0], [100.0, 200.0]])
    canvas_px = np.stack(
        [warp.map_x[frame_px[:, 1].astype(int), frame_px[:, 0].astype(int)],
         warp.map_y[frame_px[:, 1].astype(int), frame_px[:, 0].astype(int)]], axis=1
    )  # fmt: skip
    rays = np.column_stack([canvas_px, np.ones(4)]) @ np.linalg.inv(warp.K_canvas).T
    projected, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, lens.dist)
    np.testing.assert_allclose(projected.reshape(-1, 2), frame_px, atol=0.01)


@pytest.fixture(scope="module")
def wide_clip(tmp_path_factory):
    """Seed 3's 24-frame clip, preprocessed, through sfm (the default camera model) and
    undistort."""
    root = tmp_path_factory.mktemp("wide")
    dive = generate_dive(root / "dive", SEED, n_objects=1, n_frames=N_FRAMES, width=W, height=H)
    obj = next(p for p in dive.iterdir() if p.is_dir())
    preprocess_images(obj / "frames", root / "images", dive / "overlay.png")
    sfm_undistort(root, root / "images")
    return root, obj, read_json(obj / "gt.json")


@pytest.fixture(scope="module")
def known_clip(wide_clip):
    """The same frames with the dive's known calibration (gt.json's lens, as dive.yaml's
    ``camera: {model: OPENCV, params: [...]}``): sfm holds it, undistort takes it out."""
    root, _, gt = wide_clip
    return sfm_undistort(root / "known", root / "images", gt["camera"])


def ray_errors_px(camera: dict, gt: dict) -> np.ndarray:
    """Angle between the estimated and the true ray of every 4th pixel, in px at the true
    focal length, once the two bundles are rotated onto each other (a principal point off by d
    px turns the cameras by d / f, which the reconstruction takes up)."""
    from scipy.spatial.transform import Rotation

    u, v = np.meshgrid(np.arange(0, W, 4.0), np.arange(0, H, 4.0))
    uv = np.column_stack([u.ravel(), v.ravel()])
    est = colmap_camera.colmap_camera(camera).cam_from_img(uv + 0.5)
    K, dist = np.array(gt["K"]), np.array(gt["camera"]["params"][4:])
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    true = cv2.undistortPoints(uv.reshape(-1, 1, 2), K, dist, criteria=criteria).reshape(-1, 2)
    a, b = (np.column_stack([x, np.ones(len(x))]) for x in (est, true))
    a, b = (x / np.linalg.norm(x, axis=1, keepdims=True) for x in (a, b))
    a = Rotation.align_vectors(b, a)[0].apply(a)
    return np.arccos(np.clip(np.sum(a * b, axis=1), -1, 1)) * K[0, 0]


def test_sfm_self_calibrates_the_wide_distorted_lens(wide_clip):
    """Every frame registered, focal length within 2 %, k1 within 0.05 and the lens as a whole
    (f, k1, k2 and principal point together) within 3 px in the median over the frame.

    k1 is held to 0.05 rather than tighter because k2 trades off against it: sfm fits the
    lens where the frames have texture, and on this clip a k1 off by 0.05 with a k2 off by
    -0.03 moves the frame's edge by 17 px one way and 14 px the other. The ray error is the
    figure that matters; its worst is at the dark, untextured corners (15-25 px measured)."""
    root, _, gt = wide_clip
    report = read_json(root / "sfm.json")
    assert len(report["frames"]) == N_FRAMES and report["reprojection_error_px"] < 1.0
    camera = report["camera"]
    assert camera["model"] == "RADIAL"
    f, k1 = camera["params"][0], camera["params"][3]
    assert abs(f / gt["K"][0][0] - 1) < 0.02, f
    assert abs(k1 - gt["camera"]["params"][4]) < 0.05, k1
    rays = ray_errors_px(camera, gt)
    assert np.median(rays) < 3.0, (np.median(rays), np.max(rays))
    # with the distortion dropped the same rays are tens of pixels off
    pinhole = {**camera, "params": [*camera["params"][:3], 0.0, 0.0]}
    assert np.median(ray_errors_px(pinhole, gt)) > 20


def grid_lines(lens: Lens) -> list[np.ndarray]:
    """Canvas images (the lens's pinhole camera), one straight line each: five across and five
    down, out to the frame's edges where distortion is strongest."""
    warp = LensWarp(lens)
    w, h = warp.size
    images = []
    for k in np.linspace(0.08, 0.92, 5):
        for p0, p1 in (((0, k * h), (w - 1, k * h)), ((k * w, 0), (k * w, h - 1))):
            img = np.zeros((h, w), np.uint8)
            a = tuple(int(round(16 * c)) for c in p0)
            b = tuple(int(round(16 * c)) for c in p1)
            cv2.line(img, a, b, 255, 3, cv2.LINE_AA, shift=4)
            images.append(img)
    return images


def bend_px(image: np.ndarray) -> float:
    """RMS distance (px) of a drawn line's centre line from its best straight line: the
    intensity-weighted centre of the line across each 1 px step along it (so a line that
    resampling only widened is not bent)."""
    ys, xs = np.nonzero(image > 32)
    if len(xs) < 50:
        return np.nan
    wts = image[ys, xs].astype(float)
    pts = np.column_stack([xs, ys]).astype(float)
    centre = np.average(pts, axis=0, weights=wts)
    axes = np.linalg.eigh(np.cov((pts - centre).T, aweights=wts))[1]
    along, across = (pts - centre) @ axes[:, 1], (pts - centre) @ axes[:, 0]
    bins = np.round(along).astype(int)
    keep = np.bincount(bins - bins.min(), weights=wts) > 0
    mid = np.bincount(bins - bins.min(), weights=wts * across)[keep]
    mid /= np.bincount(bins - bins.min(), weights=wts)[keep]
    pos = np.arange(bins.min(), bins.max() + 1)[keep]
    fit = np.polyval(np.polyfit(pos, mid, 1), pos)
    return float(np.sqrt(np.mean((mid - fit) ** 2)))


def test_grid_lines_bent_by_the_lens_are_straight_after_undistortion(wide_clip, known_clip):
    """Straight lines (the floor grid as a pinhole camera sees it) put through the clip's lens
    as the generator does, then through the undistort stage's warp: bent by 8 px RMS on average
    in the frame (15 px at most); straight again with the dive's calibration (within 0.1 px);
    with the lens sfm found, bent by under a third as much (measured: 29 %; the lens is fitted
    where the frames have texture, and the lines cross the dark, inpainted edges too)."""
    root, _, gt = wide_clip
    params = gt["camera"]["params"]
    lens = Lens(np.array(gt["K"]), np.array(params[4:8]), W, H)
    estimated = read_json(root / "cameras.json")["camera"]
    known = read_json(known_clip / "cameras.json")["camera"]
    assert estimated["removed"] and estimated["max_shift_px"] > 50
    assert read_json(root / "cameras.json")["calibration"] == "estimated"
    assert read_json(known_clip / "cameras.json")["calibration"] == "dive.yaml"
    warp = LensWarp(lens)
    rows = []
    for line in grid_lines(lens):
        frame = warp.warp(line)
        after = [bend_px(undistort.undistort_frame(frame, c)) for c in (known, estimated)]
        if not np.isnan(after).any():  # lines the undistorted frame keeps
            rows.append([bend_px(frame), *after])
    bent, straight_known, straight_estimated = np.array(rows).T
    assert len(rows) >= 8 and bent.max() > 4.0, bent
    assert straight_known.max() < 0.1, straight_known
    assert straight_estimated.mean() < 0.35 * bent.mean(), (straight_estimated, bent)


def test_known_calibration_undistorts_frames_and_masks_onto_the_pinhole_truth(
    wide_clip, known_clip
):
    """With the dive's calibration the undistorted frames are a pinhole camera: the true
    object rendered through cameras.json's K at the true pose covers the undistorted true
    mask (IoU > 0.97); through the lens's own K (the principal point before COLMAP centred it
    in the larger undistorted frame) it does not."""
    root, obj, gt = wide_clip
    cams = read_json(known_clip / "cameras.json")
    assert cams["camera"]["raw"]["model"] == "OPENCV" and cams["camera"]["removed"]
    spec = plan_dive(SEED, 1, "normal", N_FRAMES, W, H)[0]
    scene = build_scene(spec, load_registry()[spec.model])
    stems = sorted(cams["frames"])[::6]
    und_iou, raw_k_iou = [], []
    frame = cams["frames"][stems[0]]
    size = (frame["width"], frame["height"])
    assert size[0] > W  # a barrel lens: the undistorted frame holds more
    with Renderer(*size) as renderer:
        for stem in stems:
            f = gt["frames"][stem]
            poses = [np.array(f["T_floor2cam"]), np.array(f["T_obj2cam"])]
            truth = cv2.imread(str(obj / "gt_masks" / f"{stem}.png"), 0) > 0
            und = undistort.undistort_mask(truth, cams["camera"])
            for K, scores in ((cams["frames"][stem]["K"], und_iou), (gt["K"], raw_k_iou)):
                out = renderer.render(
                    [scene.floor.render_mesh, scene.coat], poses, np.array(K), color=False
                )
                scores.append((out.masks[1] & und).sum() / (out.masks[1] | und).sum())
            img = cv2.imread(str(known_clip / "undistorted" / "images" / f"{stem}.png"))
            assert img.shape[1::-1] == size
    assert min(und_iou) > 0.97, und_iou
    assert max(raw_k_iou) < 0.8, raw_k_iou


def test_a_lens_that_moves_no_pixel_keeps_its_frames(wide_clip, tmp_path):
    """sfm's RADIAL model with k1 = k2 = 0 (a pinhole clip): undistort links the frames
    instead of resampling them and writes a PINHOLE model with the same K."""
    root, _, _ = wide_clip
    rec = pycolmap.Reconstruction(str(root / "sfm"))
    cam = next(iter(rec.cameras.values()))
    params = cam.params.copy()
    params[3:] = [1e-6, 0.0]
    cam.params = params
    assert undistort.lens_shift_px(cam) < 0.01
    (tmp_path / "sfm").mkdir()
    rec.write(tmp_path / "sfm")
    report = read_json(root / "sfm.json")
    report["camera"] = colmap_camera.camera_dict(cam)
    shutil.copy(root / "sfm.json", tmp_path / "sfm.json")
    from poseidon.core.io import write_json

    write_json(tmp_path / "sfm.json", report)
    und = tmp_path / "undistorted"
    undistort.run(
        model=tmp_path / "sfm",
        report=tmp_path / "sfm.json",
        images=root / "images",
        undistorted=und / "images",
        sparse=und / "sparse",
        cameras=tmp_path / "cameras.json",
    )
    cams = read_json(tmp_path / "cameras.json")
    assert not cams["camera"]["removed"]
    name = sorted((und / "images").iterdir())[0].name
    assert (und / "images" / name).stat().st_ino == (root / "images" / name).stat().st_ino
    out = pycolmap.Reconstruction(str(und / "sparse"))
    pinhole = next(iter(out.cameras.values()))
    assert pinhole.model.name == "PINHOLE"
    np.testing.assert_allclose(pinhole.params, [params[0], params[0], params[1], params[2]])
    K = np.array(next(iter(cams["frames"].values()))["K"])
    assert K[0, 0] == pytest.approx(params[0]) and K[0, 2] == pytest.approx(params[1] - 0.5)


@pytest.mark.parametrize(
    "model, params, roi",
    [
        ("RADIAL", [640.0, 655.3, 352.8, -0.28, 0.06], 1.0),  # strong barrel, off-centre
        ("OPENCV", [700.0, 690.0, 630.0, 370.0, 0.08, -0.02, 0.001, -0.002], 1.0),
        ("RADIAL", [560.0, 640.0, 360.0, -0.3, -0.2], None),  # folds over: the stage's roi
    ],
)
def test_frames_are_warped_as_colmaps_undistorter_warps_them(model, params, roi):
    """The remap tables give COLMAP's own undistortion (pycolmap.undistort_image) of a
    textured frame to within one grey level, the output size included."""
    cam = pycolmap.Camera(model=model, width=1280, height=720, params=params)
    if roi is None:
        roi = undistort.invertible_roi(cam)
        assert roi < 0.6
    rng = np.random.default_rng(4)
    frame = cv2.GaussianBlur((rng.random((720, 1280, 3)) * 255).astype(np.uint8), (9, 9), 3)
    bitmap = pycolmap.Bitmap.from_array(frame)
    ref, _ = pycolmap.undistort_image(undistort.undistort_options(roi), bitmap, cam)
    ref = ref.to_array().reshape(ref.height, ref.width, 3).astype(int)
    ours = undistort.resample(frame, cam, roi).astype(int)
    assert ours.shape == ref.shape
    inner = (slice(2, -2), slice(2, -2))  # the border row: COLMAP leaves it black
    diff = np.abs(ours[inner] - ref[inner])
    assert diff.max() <= 1 and diff.mean() < 0.1
