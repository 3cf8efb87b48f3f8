"""Cameras: the pinhole projection every stage uses, and the camera models a dive may name in
dive.yaml's ``camera`` (COLMAP's perspective models).

Kept apart from pycolmap so that checking a dive (when the workflow's DAG is built) imports
nothing heavy. Parameters follow COLMAP's order; pixel coordinates follow OpenCV (the centre
of the first pixel is 0, 0).
"""

from __future__ import annotations

import numpy as np


def project(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths z (N,) of camera-frame points (N, 3) through the pinhole ``K``
    (OpenCV); points at or behind the camera get non-finite pixels, without a warning."""
    p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
    K = np.asarray(K, dtype=float)
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = p[:, :2] / z[:, None] * np.diag(K)[:2] + K[:2, 2]
    return uv, z


def project_rows(
    rows: np.ndarray, T_world2cam: np.ndarray, K: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel columns u, rows v and depths z of world points given as rows (3, N), through the
    pinhole ``K`` (OpenCV) at ``T_world2cam``; non-finite pixels at or behind the camera.

    Nine scaled row sums rather than an (N, 3) product: about a third of the time on a million
    points, where BLAS threads on a 3-wide product crawl on a busy shared CPU."""
    X, Y, Z = rows
    (r0, r1, r2), t = T_world2cam[:3, :3], T_world2cam[:3, 3]
    z = r2[0] * X + r2[1] * Y + r2[2] * Z + t[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (r0[0] * X + r0[1] * Y + r0[2] * Z + t[0]) / z * K[0, 0] + K[0, 2]
        v = (r1[0] * X + r1[1] * Y + r1[2] * Z + t[1]) / z * K[1, 1] + K[1, 2]
    return u, v, z


CAMERA_MODELS = {
    "SIMPLE_PINHOLE": "f, cx, cy",
    "PINHOLE": "fx, fy, cx, cy",
    "SIMPLE_RADIAL": "f, cx, cy, k",
    "RADIAL": "f, cx, cy, k1, k2",
    "OPENCV": "fx, fy, cx, cy, k1, k2, p1, p2",
    "FULL_OPENCV": "fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6",
    "OPENCV_FISHEYE": "fx, fy, cx, cy, k1, k2, k3, k4",
}
"""Model name -> its parameters, in order."""


def camera_error(camera: dict) -> str | None:
    """What is wrong with a ``{model, params}`` camera, or with a ``{principal_point}`` one
    (``model`` optional: the model whose other parameters are estimated), or None."""
    if "principal_point" in camera:
        return _principal_point_error(camera)
    model, params = camera.get("model"), camera.get("params") or []
    if model not in CAMERA_MODELS:
        return _model_error(model)
    names = CAMERA_MODELS[model].split(", ")
    if len(params) != len(names):
        return (
            f"key 'camera.params': {model} takes {len(names)} numbers "
            f"({CAMERA_MODELS[model]}), got {len(params)}"
        )
    focal = [p for n, p in zip(names, params, strict=True) if n in ("f", "fx", "fy")]
    if min(focal) <= 0:
        return f"key 'camera.params': focal lengths must be positive, got {focal}"
    return None


def _model_error(model) -> str:
    return f"key 'camera.model': expected one of {', '.join(CAMERA_MODELS)}, got {model!r}"


def _principal_point_error(camera: dict) -> str | None:
    """What is wrong with a ``{principal_point: [cx, cy], model?}`` camera, or None."""
    pp, model = camera["principal_point"], camera.get("model")
    if "params" in camera:
        return "key 'camera': give either 'params' (the whole calibration) or 'principal_point'"
    if model is not None and model not in CAMERA_MODELS:
        return _model_error(model)
    if (
        not isinstance(pp, list | tuple)
        or len(pp) != 2
        or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in pp
        )
    ):
        return f"key 'camera.principal_point': expected [cx, cy] in pixels, got {pp!r}"
    return None
