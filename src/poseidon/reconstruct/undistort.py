"""The undistort stage: the clip's lens taken out of its frames once, after sfm.

COLMAP's undistorter (pycolmap) maps every frame and the sparse model to a pinhole camera of
the same focal length, sized so that no pixel is blank; every later stage reads these frames
and the pinhole ``K`` of cameras.json, which also records the lens that was removed. Masks
drawn on the raw frames (a dive's ``masks/``, the true masks of a synthetic dive) go through
:func:`undistort_mask` with the same camera.

A lens that moves no pixel by more than ``max_shift_px`` (a pinhole camera, or the tiny
distortion sfm finds on a distortion-free clip) keeps its frames as they are, linked not
copied: resampling would only blur them. A lens whose model folds over before the frame's
edges (a polynomial fitted to few frames can) is undistorted within the largest centred part
of the frame where it maps back to rays (COLMAP's ``roi``), recorded in cameras.json.
"""

from __future__ import annotations

import functools
import os
import shutil
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np
import pycolmap

from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, upstream_status, write_json
from poseidon.reconstruct.colmap_camera import camera_dict, colmap_camera
from poseidon.reconstruct.sfm import IMAGE_SUFFIXES, cameras_report

default_conf = {"max_shift_px": 0.25, "num_threads": -1}


def pinhole_of(cam: pycolmap.Camera) -> pycolmap.Camera:
    """The camera with its distortion dropped: same size, focal lengths and principal point."""
    fx, fy = cam.focal_length_x, cam.focal_length_y
    return pycolmap.Camera(
        model="PINHOLE",
        width=cam.width,
        height=cam.height,
        params=[fx, fy, cam.principal_point_x, cam.principal_point_y],
        camera_id=cam.camera_id,
    )


def _grid(cam: pycolmap.Camera, roi: float = 1.0, step: int = 8) -> np.ndarray:
    """Pixel centres (COLMAP convention) every ``step`` px of the centred ``roi`` fraction of
    the frame, its border included."""
    x0, x1 = (0.5 - roi / 2) * (cam.width - 1), (0.5 + roi / 2) * (cam.width - 1)
    y0, y1 = (0.5 - roi / 2) * (cam.height - 1), (0.5 + roi / 2) * (cam.height - 1)
    xs = np.unique(np.r_[np.arange(x0, x1, step), x1])
    ys = np.unique(np.r_[np.arange(y0, y1, step), y1])
    return np.stack(np.meshgrid(xs + 0.5, ys + 0.5), axis=-1).reshape(-1, 2)


def lens_shift_px(cam: pycolmap.Camera, roi: float = 1.0) -> float:
    """Largest distance (px) between where the lens puts a pixel and where its pinhole would,
    over the centred ``roi`` fraction of the frame; infinite where the model cannot map a
    pixel back to a ray. Radial and tangential distortion are largest at the border, which
    the sampled grid includes."""
    if cam.is_undistorted():
        return 0.0
    uv = _grid(cam, roi)
    rays = cam.cam_from_img(uv)
    if not np.isfinite(rays).all():
        return float("inf")
    pinhole = pinhole_of(cam).img_from_cam(np.column_stack([rays, np.ones(len(rays))]))
    return float(np.max(np.linalg.norm(pinhole - uv, axis=1)))


def invertible_roi(cam: pycolmap.Camera) -> float:
    """The largest centred fraction of the frame (in steps of 2 %) where the lens maps every
    pixel back to a ray: 1 for any lens that does not fold over."""
    roi = 1.0
    while roi > 0.3 and not np.isfinite(cam.cam_from_img(_grid(cam, roi))).all():
        roi -= 0.02
    return round(roi, 2)


def undistort_options(roi: float = 1.0) -> pycolmap.UndistortCameraOptions:
    """COLMAP's undistortion settings: no blank pixels, within the centred ``roi``."""
    opts = pycolmap.UndistortCameraOptions()
    opts.roi_min_x = opts.roi_min_y = 0.5 - roi / 2
    opts.roi_max_x = opts.roi_max_y = 0.5 + roi / 2
    return opts


def undistort_frame(image: np.ndarray, camera: dict) -> np.ndarray:
    """A raw frame (uint8, H x W or H x W x 3) in the undistorted frame of cameras.json's
    ``camera`` entry (``raw``: the lens; ``removed``: whether the frames were resampled), by
    the same warp as the undistort stage's."""
    if not camera.get("removed"):
        return image
    return resample(image, colmap_camera(camera["raw"]), camera.get("roi", 1.0))


def resample(image: np.ndarray, cam: pycolmap.Camera, roi: float = 1.0) -> np.ndarray:
    """``image`` taken through COLMAP's undistortion of the lens ``cam`` (within ``roi``)."""
    if image.shape[:2] != (cam.height, cam.width):
        raise ValueError(
            f"image is {image.shape[1]}x{image.shape[0]}, its frames {cam.width}x{cam.height}"
        )
    map1, map2 = _maps(cam.model.name, tuple(cam.params), cam.width, cam.height, roi)
    return cv2.remap(
        np.ascontiguousarray(image, dtype=np.uint8), map1, map2, cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
    )  # fmt: skip


@functools.lru_cache(maxsize=4)
def _maps(model: str, params: tuple, width: int, height: int, roi: float):
    """OpenCV remap tables of COLMAP's undistortion (``pycolmap.undistort_image``): each pixel
    centre of the undistorted camera, as a ray, through the lens, back to the frame's pixel
    coordinates (OpenCV's centre convention). Built once per lens: COLMAP's undistorter
    redoes this for every frame, at 25 times the cost of the warp itself. The bilinear weights
    are OpenCV's (1/32 px); the pixels differ from COLMAP's by at most one grey level."""
    cam = pycolmap.Camera(model=model, width=width, height=height, params=list(params))
    und = pycolmap.undistort_camera(undistort_options(roi), cam)
    xs, ys = np.meshgrid(np.arange(und.width) + 0.5, np.arange(und.height) + 0.5)
    rays = und.cam_from_img(np.column_stack([xs.ravel(), ys.ravel()]))
    src = cam.img_from_cam(np.column_stack([rays, np.ones(len(rays))])) - 0.5
    src[~np.isfinite(src)] = -2.0  # no ray: outside the frame, black
    src = src.astype(np.float32).reshape(und.height, und.width, 2)
    return cv2.convertMaps(src[..., 0], src[..., 1], cv2.CV_16SC2)


def undistort_mask(mask: np.ndarray, camera: dict) -> np.ndarray:
    """A raw-frame mask (bool, H x W) in the undistorted frame (see :func:`undistort_frame`)."""
    if not camera.get("removed"):
        return mask
    return undistort_frame(mask.astype(np.uint8) * 255, camera) >= 128


def _link_frames(image_dir: Path, out_images: Path, names: list[str]) -> None:
    for name in names:
        try:
            os.link(image_dir / name, out_images / name)
        except OSError:  # another filesystem: copy
            shutil.copy2(image_dir / name, out_images / name)


def undistorted_model(sfm_dir: Path, image_dir: Path, name: str, roi: float):
    """The sfm model through the pinhole camera, by COLMAP's undistorter. It writes the
    whole model whatever frames it is given, so it is given one (the frames themselves are
    resampled by :func:`_undistort_file`)."""
    with tempfile.TemporaryDirectory(dir=Path(sfm_dir).parent, prefix=".undistort-") as tmp:
        pycolmap.undistort_images(
            tmp, sfm_dir, image_dir, image_names=[name],
            copy_policy=pycolmap.FileCopyType.softlink, undistort_options=undistort_options(roi),
        )  # fmt: skip
        return pycolmap.Reconstruction(str(Path(tmp) / "sparse"))


def _undistort_file(src: Path, dst: Path, cam: pycolmap.Camera, roi: float) -> None:
    """One frame resampled as COLMAP's undistorter does it (the same warp), written by
    OpenCV at its fast PNG setting: COLMAP's writer spends 4x longer compressing each
    frame for files 8 % smaller."""
    image = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{src}: cannot be decoded as an image")
    if not cv2.imwrite(str(dst), resample(image, cam, roi)):
        raise ValueError(f"{dst}: cannot be written")


def run(
    *,
    model: Path,
    report: Path,
    images: Path,
    undistorted: Path,
    sparse: Path,
    cameras: Path,
    conf: dict | None = None,
    threads: int | None = None,
) -> Path:
    """The undistort stage: the frames of ``images`` and the sfm ``model`` (with its
    ``report``, sfm.json) through a pinhole camera; writes the frames to ``undistorted``, the
    pinhole model to ``sparse`` and ``cameras`` (cameras.json), which it returns. An sfm
    failure is passed on: cameras.json has no frames and the same status, and the frames are
    kept as they are (for the QA pictures that say why)."""
    conf = merge_conf(default_conf, conf, "undistort")
    if threads:
        conf["num_threads"] = threads
    sfm_dir, image_dir, cameras_json = Path(model), Path(images), Path(cameras)
    report = read_json(report)
    out_images, out_model = Path(undistorted), Path(sparse)
    for folder in (out_images, out_model):
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
    status = upstream_status(report)
    if status != "ok":
        names = sorted(
            p.name for p in Path(image_dir).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES
        )
        _link_frames(Path(image_dir), out_images, names)
        return write_json(cameras_json, {**report, "stage": "undistort", "camera": None})
    rec = pycolmap.Reconstruction(str(sfm_dir))
    if rec.num_cameras() != 1:
        raise ValueError(f"{sfm_dir}: {rec.num_cameras()} cameras; the sfm stage makes one")
    raw = next(iter(rec.cameras.values()))
    roi = invertible_roi(raw)
    shift = lens_shift_px(raw, roi)
    names = sorted(im.name for im in rec.images.values() if im.has_pose)
    removed = shift > conf["max_shift_px"]
    if roi < 1.0:
        print(
            f"undistort: the lens's model folds over beyond the centred {roi:.0%} of the "
            "frame; the undistorted frames keep that part",
            file=sys.stderr,
        )
    if removed:
        rec = undistorted_model(sfm_dir, image_dir, names[0], roi)
        workers = conf["num_threads"] if conf["num_threads"] > 0 else os.cpu_count() or 1
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(
                pool.map(lambda n: _undistort_file(image_dir / n, out_images / n, raw, roi), names)
            )
    else:
        rec.cameras[raw.camera_id] = pinhole_of(raw)
        _link_frames(Path(image_dir), out_images, names)
    rec.write(out_model)
    print(
        f"undistort: lens {raw.model.name} moves pixels by up to {shift:.2f} px; frames "
        f"{'resampled' if removed else 'kept as they are'}",
        file=sys.stderr,
    )
    camera = {
        "raw": report["camera"],
        "pinhole": camera_dict(next(iter(rec.cameras.values()))),
        "removed": removed,
        "max_shift_px": round(shift, 3),
        "roi": roi,
    }
    out = {
        **cameras_report(rec, [], report["reprojection_error_px"]),
        "stage": "undistort",
        "calibration": report.get("calibration", "estimated"),
        "camera": camera,
        "failed": report["failed"],
    }
    return write_json(cameras_json, out)
