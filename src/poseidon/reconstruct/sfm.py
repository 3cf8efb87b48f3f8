"""The sfm stage (paper 3.7): COLMAP structure-from-motion of one clip, in-process with pycolmap.

SIFT on contrast-equalised frames (deep-sea footage is dark and flat), matching of neighbours
in time plus loop partners found by retrieval (:mod:`poseidon.reconstruct.pairs`), incremental
mapping with one shared camera: unknown intrinsics (focal length, radial distortion, then the
principal point) are refined, the dive's known camera is held fixed, and a principal point the
dive gives alone is held while the rest of the lens is refined. The largest model is
kept; the undistort stage then takes its lens out of the frames.

COLMAP's sequential matcher (and the retrieval schedule's time window) pairs images by database
id, not by name, so the frames are added to the database one by one in time order (name order,
as in the dive format).

COLMAP puts the origin of pixel coordinates at the corner of the first pixel, OpenCV at its
centre: principal points are shifted by half a pixel on the way in and out
(:mod:`poseidon.reconstruct.colmap_camera`).
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pycolmap

from poseidon.core.config import merge_conf
from poseidon.core.gpu import cuda_unavailable
from poseidon.core.io import write_json
from poseidon.geometry.transforms import invert
from poseidon.reconstruct import pairs
from poseidon.reconstruct.colmap_camera import (
    camera_dict,
    given_principal_point,
    known_camera,
    to_opencv,
)

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg"}

default_conf = {
    "camera_model": "RADIAL",
    "refine_principal_point": True,
    "principal_point_min_frames": 20,
    "focal_length_factor": 0.7,
    "retry_focal_factors": [0.5, 0.8, 1.6],
    "retry_below": 0.8,
    "mapper": {
        "init_min_num_inliers": 100,
        "abs_pose_min_num_inliers": 30,
        "abs_pose_min_inlier_ratio": 0.25,
    },
    "relaxed_mapper": {
        "init_min_num_inliers": 50,
        "abs_pose_min_num_inliers": 15,
        "abs_pose_min_inlier_ratio": 0.15,
    },
    "min_registered_fraction": 0.5,
    "max_num_features": 4096,
    "peak_threshold": 0.004,
    "clahe_clip": 2.0,
    "matching": "retrieval",
    "overlap": 10,
    "quadratic_overlap": False,
    "loop_pairs": 5,
    "vocabulary_words": 1024,
    "min_num_inliers": 15,
    "num_threads": -1,
    "seed": 0,
    "deterministic": True,
    "ba_function_tolerance": 1e-6,
    "ba_skip_redundant_points": True,
    "final_loss": "cauchy",
    "final_loss_scale_px": 0.5,
    "device": "auto",
}


class SfmError(RuntimeError):
    """Structure-from-motion could not reconstruct the clip."""


def list_images(image_dir: Path) -> list[str]:
    """Image file names of ``image_dir`` in time order (name order)."""
    names = sorted(p.name for p in Path(image_dir).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not names:
        raise SfmError(f"{image_dir}: no images to reconstruct")
    return names


def _contrast_copies(image_dir: Path, names: list[str], out_dir: Path, clip: float) -> Path:
    """Grey CLAHE copies of the frames for feature extraction (same names)."""
    clahe = cv2.createCLAHE(clipLimit=clip, tileGridSize=(8, 8))
    for name in names:
        grey = cv2.imread(str(image_dir / name), cv2.IMREAD_GRAYSCALE)
        if grey is None:
            raise SfmError(f"{image_dir / name}: cannot be decoded as an image")
        cv2.imwrite(str(out_dir / name), clahe.apply(grey))
    return out_dir


def _reader_options(conf: dict, camera: tuple[str, list] | None) -> pycolmap.ImageReaderOptions:
    opts = pycolmap.ImageReaderOptions()
    opts.default_focal_length_factor = conf["focal_length_factor"]
    if camera is None:
        opts.camera_model = conf["camera_model"]
    else:
        opts.camera_model = camera[0]
        opts.camera_params = ",".join(f"{p:.10g}" for p in camera[1])
    return opts


def create_database(
    database: Path, image_dir: Path, names: list[str], reader: pycolmap.ImageReaderOptions
) -> None:
    """A database with one shared camera and the images added in the order of ``names``."""
    pycolmap.Database.open(database).close()
    for i, name in enumerate(names):
        if i == 1:
            reader.existing_camera_id = 1
        pycolmap.import_images(
            database, image_dir, pycolmap.CameraMode.SINGLE, image_names=[name], options=reader
        )


def sift_device(conf: dict) -> pycolmap.Device:
    """Where SIFT extraction and matching run: ``sfm.device`` ``cuda`` or ``cpu``; ``auto`` the
    GPU where pycolmap has CUDA and the driver reports a device. pycolmap's own ``auto`` takes
    the GPU whenever the build has CUDA, and fails on a machine that has none."""
    device = conf["device"]
    if device not in ("auto", "cpu", "cuda"):
        raise ValueError(f"sfm.device: expected auto, cpu or cuda, got {device!r}")
    if device == "auto":
        device = "cuda" if cuda_unavailable(pycolmap.has_cuda, "pycolmap") is None else "cpu"
    return pycolmap.Device.cuda if device == "cuda" else pycolmap.Device.cpu


def extract(database: Path, image_dir: Path, names: list[str], conf: dict, reader) -> None:
    """SIFT keypoints and descriptors of every image into the database."""
    opts = pycolmap.FeatureExtractionOptions()
    opts.num_threads = conf["num_threads"]
    opts.sift.max_num_features = conf["max_num_features"]
    opts.sift.peak_threshold = conf["peak_threshold"]
    pycolmap.extract_features(
        database,
        image_dir,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=opts,
        device=sift_device(conf),
    )


MATCHING = ("retrieval", "sequential", "exhaustive")


def matching_mode(conf: dict) -> str:
    """``sfm.matching``, checked: ``retrieval``, ``sequential`` or ``exhaustive``."""
    mode = conf["matching"]
    if mode not in MATCHING:
        raise ValueError(f"sfm.matching: expected one of {', '.join(MATCHING)}, got {mode!r}")
    return mode


def serial_threads(conf: dict) -> int:
    """Threads of matching and mapping: one where ``deterministic`` asks for runs that repeat
    (COLMAP's threaded CPU matcher now and then returns other matches for a pair, and its
    threaded bundle adjustment sums in another order), else the stage's."""
    return 1 if conf["deterministic"] else conf["num_threads"]


def match(database: Path, mode: str, conf: dict, work_dir: Path) -> int:
    """Match image pairs and verify them geometrically (two-view geometry); ``retrieval``
    writes its match list into ``work_dir``. Returns the number of pairs matched."""
    opts = pycolmap.FeatureMatchingOptions()
    opts.num_threads = serial_threads(conf)
    verify = pycolmap.TwoViewGeometryOptions()
    verify.min_num_inliers = conf["min_num_inliers"]
    verify.ransac.random_seed = conf["seed"]
    if mode == "retrieval":
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = Path(work_dir) / "pairs.txt"
        pairs.write_pairs(
            pairing.match_list_path, database, conf["overlap"], conf["loop_pairs"],
            conf["vocabulary_words"], conf["seed"],
        )  # fmt: skip
        pycolmap.match_image_pairs(database, opts, pairing, verify, device=sift_device(conf))
    elif mode == "sequential":
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = conf["overlap"]
        pairing.quadratic_overlap = conf["quadratic_overlap"]
        pycolmap.match_sequential(database, opts, pairing, verify, device=sift_device(conf))
    else:
        pycolmap.match_exhaustive(
            database,
            opts,
            pycolmap.ExhaustivePairingOptions(),
            verify,
            device=sift_device(conf),
        )
    db = pycolmap.Database.open(database)
    try:
        return int(db.num_matched_image_pairs())
    finally:
        db.close()


def map_incremental(
    database: Path,
    image_dir: Path,
    work_dir: Path,
    conf: dict,
    fixed_intrinsics: bool,
    relaxed: bool = False,
) -> pycolmap.Reconstruction:
    """Incremental mapping under the ``mapper`` thresholds (``relaxed_mapper`` where
    ``relaxed``); the model with the most registered images."""
    opts = pycolmap.IncrementalPipelineOptions()
    for name, value in conf["relaxed_mapper" if relaxed else "mapper"].items():
        setattr(opts.mapper, name, value)
    opts.num_threads = serial_threads(conf)
    opts.random_seed = conf["seed"]
    opts.min_num_matches = conf["min_num_inliers"]
    opts.ba_refine_focal_length = not fixed_intrinsics
    # The principal point is refined only in the final adjustment (refine_principal_point):
    # COLMAP's mapper drifts it while few images constrain it.
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = not fixed_intrinsics
    opts.mapper.abs_pose_refine_focal_length = not fixed_intrinsics
    opts.mapper.abs_pose_refine_extra_params = not fixed_intrinsics
    opts.ba_local_function_tolerance = conf["ba_function_tolerance"]
    opts.ba_global_function_tolerance = conf["ba_function_tolerance"]
    opts.mapper.ba_global_ignore_redundant_points3D = conf["ba_skip_redundant_points"]
    models = pycolmap.incremental_mapping(database, image_dir, work_dir, opts)
    if not models:
        raise SfmError(
            f"{database}: COLMAP registered no image pair; the clip may lack texture or overlap"
        )
    return max(models.values(), key=lambda r: (r.num_reg_images(), r.num_points3D()))


def _set_camera_start(
    database: Path, factor: float | None = None, principal_point: list | None = None
) -> None:
    """The shared camera's starting focal length, ``factor`` x the larger side, and principal
    point (COLMAP pixels); None leaves either as it is."""
    db = pycolmap.Database.open(database)
    try:
        cam = db.read_camera(1)
        params = cam.params.copy()
        if factor is not None:
            params[cam.focal_length_idxs()] = factor * max(cam.width, cam.height)
        if principal_point is not None:
            params[cam.principal_point_idxs()] = principal_point
        cam.params = params
        db.update_camera(cam)
    finally:
        db.close()


def _model_rank(rec: pycolmap.Reconstruction) -> tuple[int, float]:
    return rec.num_reg_images(), -rec.compute_mean_reprojection_error()


def map_robustly(
    database: Path, image_dir: Path, work_dir: Path, conf: dict, n_images: int, known: bool
) -> pycolmap.Reconstruction:
    """Incremental mapping until ``retry_below`` of the frames are registered: under the
    ``mapper`` thresholds, then the ``relaxed_mapper`` ones; with unknown intrinsics, each
    from the configured focal-length prior and then from each of ``retry_focal_factors``.
    The model with the most frames (then the lowest reprojection error) is kept.

    A wide-angle lens is 2-3 times shorter than COLMAP's usual prior, and a mapper that
    starts that far off with strong distortion can lose all but two frames. Turbid water
    and marine snow leave neighbouring frames 20-80 verified matches instead of hundreds:
    COLMAP's 30 inliers to register a frame then stop the model at its first pair (2 of 30
    frames on 3 of 10 hard synthetic clips), where 15 register the whole clip."""
    factors = [None] if known else [conf["focal_length_factor"], *conf["retry_focal_factors"]]
    attempts = [(relaxed, f) for relaxed in (False, True) for f in factors]
    best, error = None, None
    for k, (relaxed, factor) in enumerate(attempts):
        if best is not None and best.num_reg_images() >= conf["retry_below"] * n_images:
            break
        if k:
            how = " with the relaxed_mapper thresholds" if relaxed else ""
            start = f" from a focal length of {factor:g} x the larger side" if factor else ""
            print(
                f"sfm: {best.num_reg_images() if best else 0} of {n_images} frames registered; "
                f"mapping again{how}{start}",
                file=sys.stderr,
            )
        if factor is not None and k:
            _set_camera_start(database, factor)
        out = Path(work_dir) / f"models-{k}"
        out.mkdir()
        try:
            rec = map_incremental(database, image_dir, out, conf, known, relaxed)
        except SfmError as exc:
            error = exc
            continue
        if best is None or _model_rank(rec) > _model_rank(best):
            best = rec
    if best is None:
        raise error
    return best


def final_adjustment(
    rec: pycolmap.Reconstruction, conf: dict, refine_principal_point: bool = True
) -> None:
    """Global bundle adjustment of the whole model with the lens free (the principal point
    too where ``refine_principal_point``), under the robust ``final_loss`` (scale
    ``final_loss_scale_px``). Features whose image position moves with the camera
    (highlights and lamp shadows on the object) are no gross outliers, but under squared
    residuals they pull f, the principal point and the poses together along the clip's
    weakest direction: with the true poses held, a clip's f came out 0.03 % off, free 1.27 %
    off at the same reprojection error."""
    opts = pycolmap.BundleAdjustmentOptions()
    opts.refine_principal_point = refine_principal_point
    opts.print_summary = False
    opts.ceres.loss_function_type = getattr(pycolmap.LossFunctionType, conf["final_loss"].upper())
    opts.ceres.loss_function_scale = conf["final_loss_scale_px"]
    opts.ceres.solver_options.num_threads = serial_threads(conf)
    opts.ceres.solver_options.function_tolerance = conf["ba_function_tolerance"]
    pycolmap.bundle_adjustment(rec, opts)


def reprojection_errors(rec: pycolmap.Reconstruction) -> np.ndarray:
    """Reprojection error (px) of every observation of every 3D point."""
    errors = []
    for image in rec.images.values():
        if not image.has_pose:
            continue
        obs = [p for p in image.points2D if p.has_point3D()]
        if not obs:
            continue
        xy = np.array([p.xy for p in obs])
        xyz = np.array([rec.points3D[p.point3D_id].xyz for p in obs])
        uv = image.camera.img_from_cam(image.cam_from_world() * xyz, check_cheirality=False)
        errors.append(np.linalg.norm(uv - xy, axis=1))
    return np.concatenate(errors) if errors else np.zeros(0)


def cameras_report(
    rec: pycolmap.Reconstruction, names: list[str], reprojection_error: float | None = None
) -> dict:
    """sfm.json: the estimated camera (lens included), K and T_cam2world of each registered
    frame (COLMAP frame), failed frames; the median reprojection error is measured unless
    given (the undistort stage passes on sfm's)."""
    frames = {}
    camera = None
    for image in sorted(rec.images.values(), key=lambda im: im.name):
        if not image.has_pose:
            continue
        cam = image.camera
        camera = camera or camera_dict(cam)
        T_world2cam = np.vstack([image.cam_from_world().matrix(), [0.0, 0.0, 0.0, 1.0]])
        frames[Path(image.name).stem] = {
            "K": to_opencv(cam.calibration_matrix()),
            "T_cam2world": invert(T_world2cam),
            "width": int(cam.width),
            "height": int(cam.height),
        }
    if reprojection_error is None:
        errors = reprojection_errors(rec)
        reprojection_error = float(np.median(errors)) if len(errors) else None
    return {
        "units": "unscaled",
        "stage": "sfm",
        "status": "ok",
        "camera": camera,
        "frames": frames,
        "failed": [Path(n).stem for n in names if Path(n).stem not in frames],
        "reprojection_error_px": reprojection_error,
        "n_points3D": int(rec.num_points3D()),
    }


def run(
    *,
    images: Path,
    model: Path,
    report: Path,
    conf: dict | None = None,
    threads: int | None = None,
    camera: dict | None = None,
    crop: list[int] | None = None,
) -> Path:
    """The sfm stage: reconstruct the frames of ``images`` into ``model`` (COLMAP model and
    database.db) and write ``report`` (sfm.json); ``camera``/``crop`` are dive.yaml's.
    Returns ``report``. COLMAP logs to stderr (file descriptor 2). A clip COLMAP cannot
    reconstruct gets an sfm.json with no frames and a ``status`` saying why, which the
    object's later stages pass on: one such object never stops the dive."""
    conf = merge_conf(default_conf, conf, "sfm")
    if threads:
        conf["num_threads"] = threads
    image_dir, output_dir = Path(images), Path(model)
    known = known_camera(camera, crop)
    principal_point = given_principal_point(camera, crop)
    if principal_point is not None and camera.get("model"):
        conf["camera_model"] = camera["model"]
    if output_dir.exists():
        shutil.rmtree(output_dir)
    output_dir.mkdir(parents=True)
    names = sorted(p.name for p in image_dir.iterdir()) if image_dir.is_dir() else []
    try:
        names = list_images(image_dir)
        result = reconstruct(conf, image_dir, output_dir, names, known, principal_point)
    except SfmError as exc:
        print(f"sfm failed: {exc}", file=sys.stderr)
        result = failed_report(names, f"sfm: {exc}")
    return write_json(report, result)


def failed_report(names: list[str], status: str) -> dict:
    """sfm.json of a clip that could not be reconstructed: no frames, every one failed."""
    return {
        "units": "unscaled",
        "stage": "sfm",
        "status": status,
        "camera": None,
        "frames": {},
        "failed": [Path(n).stem for n in names],
        "reprojection_error_px": None,
        "n_points3D": 0,
    }


def reconstruct(
    conf: dict,
    image_dir: Path,
    output_dir: Path,
    names: list[str],
    known: tuple | None,
    principal_point: list | None = None,
) -> dict:
    """SIFT, matching and incremental mapping into ``output_dir``; the sfm.json content.
    ``known``: the dive's whole camera (model, params), held fixed; ``principal_point``: the
    dive's principal point alone (COLMAP pixels), held while the rest of the lens is refined."""
    mode = matching_mode(conf)
    database = output_dir / "database.db"
    pycolmap.set_random_seed(conf["seed"])
    reader = _reader_options(conf, known)
    with tempfile.TemporaryDirectory(dir=output_dir) as tmp:
        tmp = Path(tmp)
        features_dir = image_dir
        if conf["clahe_clip"] > 0:
            features_dir = _contrast_copies(image_dir, names, tmp, conf["clahe_clip"])
        create_database(database, features_dir, names, reader)
        if principal_point is not None:
            _set_camera_start(database, principal_point=principal_point)
        extract(database, features_dir, names, conf, reader)
        n_pairs = match(database, mode, conf, tmp)
        rec = map_robustly(database, image_dir, tmp, conf, len(names), known is not None)
    n_reg = rec.num_reg_images()
    if n_reg < conf["min_registered_fraction"] * len(names):
        raise SfmError(
            f"only {n_reg} of {len(names)} frames registered (sfm.min_registered_fraction "
            f"{conf['min_registered_fraction']:g}): too few matches between the frames "
            "(turbid water, marine snow, a bare floor, or a camera moving too fast)"
        )
    enough = rec.num_reg_images() >= conf["principal_point_min_frames"]
    if known is None and principal_point is not None:
        final_adjustment(rec, conf, refine_principal_point=False)
    elif known is None and conf["refine_principal_point"] and enough:
        final_adjustment(rec, conf)
    rec.write(output_dir)
    device = "cuda" if sift_device(conf) == pycolmap.Device.cuda else "cpu"
    calibration = "estimated"
    if known is not None:
        calibration = "dive.yaml"
    elif principal_point is not None:
        calibration = "principal point from dive.yaml"
    return {
        **cameras_report(rec, names),
        "calibration": calibration,
        "matching": mode,
        "n_pairs": n_pairs,
        "device": device,
    }
