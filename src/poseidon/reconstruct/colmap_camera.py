"""COLMAP cameras and the dive format's: the half-pixel shift of the principal point.

COLMAP puts the origin of pixel coordinates at the corner of the first pixel, OpenCV (and the
dive format, cameras.json and sfm.json) at its centre.
"""

from __future__ import annotations

import numpy as np
import pycolmap

from poseidon.geometry.camera import camera_error


def to_opencv(K: np.ndarray) -> np.ndarray:
    """OpenCV intrinsics (pixel centres at integers) of a COLMAP calibration matrix."""
    K = np.array(K, dtype=float)
    K[:2, 2] -= 0.5
    return K


def known_camera(camera: dict | None, crop: list[int] | None = None) -> tuple[str, list] | None:
    """COLMAP (model, params) of the dive's known camera, principal point moved into the crop.

    ``camera`` is dive.yaml's ``{model, params}`` of the full frame in COLMAP's parameter
    order (e.g. OPENCV: ``[fx, fy, cx, cy, k1, k2, p1, p2]``) and OpenCV pixels (the centre of
    the first pixel is 0, 0); ``crop`` is the dive's ``[x0, y0, x1, y1]``.
    """
    if not camera or "params" not in camera:
        return None
    why = camera_error(camera)
    if why:
        raise ValueError(f"dive.yaml {why}")
    model, params = camera["model"], [float(p) for p in camera["params"]]
    probe = pycolmap.Camera.create_from_model_name(0, model, 1.0, 2, 2)
    ix, iy = probe.principal_point_idxs()
    x0, y0 = (crop[0], crop[1]) if crop else (0, 0)
    params[ix] += 0.5 - x0
    params[iy] += 0.5 - y0
    return model, params


def given_principal_point(camera: dict | None, crop: list[int] | None = None) -> list | None:
    """COLMAP (cx, cy) of dive.yaml's ``camera: {principal_point: [cx, cy]}`` (OpenCV pixels of
    the full frame), moved into the crop; None where the camera gives no principal point alone.
    """
    if not camera or "principal_point" not in camera:
        return None
    why = camera_error(camera)
    if why:
        raise ValueError(f"dive.yaml {why}")
    x0, y0 = (crop[0], crop[1]) if crop else (0, 0)
    cx, cy = (float(v) for v in camera["principal_point"])
    return [cx + 0.5 - x0, cy + 0.5 - y0]


def camera_dict(cam: pycolmap.Camera) -> dict:
    """A COLMAP camera as JSON: model, params in OpenCV pixels (as dive.yaml's), size."""
    params = [float(p) for p in cam.params]
    for i in cam.principal_point_idxs():
        params[i] -= 0.5
    return {
        "model": cam.model.name,
        "params": params,
        "width": int(cam.width),
        "height": int(cam.height),
    }


def colmap_camera(camera: dict) -> pycolmap.Camera:
    """The COLMAP camera of a :func:`camera_dict`."""
    cam = pycolmap.Camera(
        model=camera["model"],
        width=camera["width"],
        height=camera["height"],
        params=camera["params"],
    )
    params = cam.params.copy()
    params[cam.principal_point_idxs()] += 0.5
    cam.params = params
    return cam
