"""The ROV lamp, applied in post: Lambertian shading, spot cone, inverse-square falloff and
shadows, from flat albedo, normals and depth rendered by ``poseidon.geometry.render``.

Shading in numpy instead of pyrender's PBR shader is several times faster on a software
OpenGL driver, and keeps radiance unclipped until the camera's exposure is set. Shadows come
from a depth map rendered from the lamp (classic shadow mapping).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter

from poseidon.geometry.render import Light
from poseidon.geometry.transforms import invert


def lamp_pose(lamp: Light) -> np.ndarray:
    """T_cam2lamp: the lamp's own OpenCV-like frame, z along its beam."""
    position = np.asarray(lamp.position, dtype=float)
    direction = np.asarray(lamp.direction, dtype=float)
    z = direction / np.linalg.norm(direction)
    x = np.cross(z, [0.0, -1.0, 0.0])  # the camera frame's up is -y
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T_lamp2cam = np.eye(4)
    T_lamp2cam[:3, :3] = np.column_stack([x, y, z])
    T_lamp2cam[:3, 3] = position
    return invert(T_lamp2cam)


def lamp_intrinsics(lamp: Light, width: int, height: int) -> np.ndarray:
    """Pinhole K of the lamp's shadow map, wide enough to hold its whole cone."""
    half = min(lamp.outer_cone + 0.1, 1.45)
    f = 0.5 * min(width, height) / np.tan(half)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def lit_fraction(
    points: np.ndarray, T_cam2lamp: np.ndarray, K_lamp: np.ndarray, lamp_depth: np.ndarray
) -> np.ndarray:
    """1 where (H, W, 3) camera-frame points see the lamp, 0 where something is in between."""
    h, w = lamp_depth.shape
    R, t = T_cam2lamp[:3, :3].astype(np.float32), T_cam2lamp[:3, 3].astype(np.float32)
    p = points @ R.T + t
    z = p[..., 2]
    safe = np.where(z > 1e-3, z, 1.0)
    u = np.rint(K_lamp[0, 0] * p[..., 0] / safe + K_lamp[0, 2]).astype(np.int64)
    v = np.rint(K_lamp[1, 1] * p[..., 1] / safe + K_lamp[1, 2]).astype(np.int64)
    inside = (z > 1e-3) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    # The largest depth of a 3x3 neighbourhood and a depth-proportional bias keep the floor,
    # seen at grazing angles, from shadowing itself.
    occluder = maximum_filter(np.where(lamp_depth > 0, lamp_depth, np.inf), size=3)
    blocked = np.zeros(z.shape, bool)
    blocked[inside] = z[inside] > occluder[v[inside], u[inside]] * 1.02 + 0.01
    return (~blocked).astype(np.float32)


def shade(
    albedo: np.ndarray,
    normals: np.ndarray,
    points: np.ndarray,
    lamp: Light,
    lit: np.ndarray,
    ambient: float,
    specular: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Linear radiance (H, W, 3) and lamp-to-surface distance (H, W) of a lamp-lit scene.

    ``albedo`` is linear RGB, ``normals`` and ``points`` are in the camera frame, ``lit`` is the
    shadow factor; ``specular`` (H, W) weights a faint highlight (wet metal).
    """
    f32 = np.float32
    to_light = np.asarray(lamp.position, dtype=f32) - points
    dist = np.sqrt(np.einsum("ijk,ijk->ij", to_light, to_light))
    l_hat = to_light / np.maximum(dist, f32(1e-6))[..., None]
    ndl = np.clip(np.einsum("ijk,ijk->ij", normals, l_hat), 0.0, None)
    beam = np.asarray(lamp.direction, dtype=f32)
    beam /= np.linalg.norm(beam)
    cos_i, cos_o = np.cos(lamp.inner_cone), np.cos(lamp.outer_cone)
    cone = np.clip((-(l_hat @ beam) - f32(cos_o)) / f32(max(cos_i - cos_o, 1e-3)), 0.0, 1.0)
    irradiance = f32(lamp.intensity / np.pi) * cone * cone * lit / np.maximum(dist, f32(0.05)) ** 2
    radiance = albedo * (ndl * irradiance + f32(ambient))[..., None]
    if specular is not None:
        sel = specular > 0
        view = -points[sel]
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), f32(1e-6))
        half = l_hat[sel] + view
        half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), f32(1e-6))
        ndh = np.clip(np.einsum("ij,ij->i", normals[sel], half), 0.0, 1.0)
        radiance[sel] += (specular[sel] * ndh**24 * irradiance[sel])[:, None]
    return radiance.astype(np.float32), dist.astype(np.float32)
