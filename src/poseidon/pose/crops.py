"""The crop geometry FoundPose shares between templates and queries (paper section 3.8).

A crop is what a virtual camera sees that shares the real camera's centre, is rotated to look
through the centre of the object's box, and has the focal length and principal point that fit
the box, padded, into a square: a template's pose in its crop camera is a pose in a real
camera. Descriptors are per 14 x 14 patch of the crop.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from poseidon.pose.features import PATCH_SIZE


def _rotation_to_z(d: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``d`` to +z."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(d, z)
    s, c = np.linalg.norm(axis), float(d @ z)
    if s < 1e-12:
        return np.eye(3)
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def crop_camera(rays: np.ndarray, size: int, rel_pad: float) -> tuple[np.ndarray, np.ndarray]:
    """(K_crop, R_cam2crop) of the virtual camera that frames rays (N, 3) in a square crop.

    The crop camera shares the centre of the camera the rays are in and is rotated to look
    through the centre of their box; its focal length fits the box, grown by ``rel_pad`` of
    its larger side on each side, into ``size`` pixels, centred.
    """
    rays = np.asarray(rays, float)
    xy = rays[:, :2] / rays[:, 2:3]
    centre = (xy.min(axis=0) + xy.max(axis=0)) / 2.0
    d = np.array([centre[0], centre[1], 1.0])
    R = _rotation_to_z(d / np.linalg.norm(d))
    r = rays @ R.T
    xy = r[:, :2] / r[:, 2:3]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    side = float(np.max(hi - lo)) * (1.0 + 2.0 * rel_pad)
    f = size / max(side, 1e-9)
    c = (size - 1) / 2.0 - f * (lo + hi) / 2.0
    K = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    return K, R


def pixel_rays(points_px: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-frame rays (N, 3) through pixels (N, 2) of intrinsics K."""
    pts = np.asarray(points_px, float).reshape(-1, 2)
    return np.column_stack([pts, np.ones(len(pts))]) @ np.linalg.inv(K).T


def outline_pixels(mask: np.ndarray) -> np.ndarray:
    """(N, 2) pixel coordinates (x, y) of the outer pixel corners of a mask's outline."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    pts = np.concatenate([c.reshape(-1, 2) for c in contours]).astype(float)
    # Pixel (x, y) covers [x - 0.5, x + 0.5]: take the corners, so the box is the mask's.
    offsets = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    return (pts[:, None, :] + offsets[None]).reshape(-1, 2)


def crop_homography(K: np.ndarray, K_crop: np.ndarray, R_cam2crop: np.ndarray) -> np.ndarray:
    """3x3 homography from the camera's pixels to the crop's (a pure rotation between them)."""
    return K_crop @ R_cam2crop @ np.linalg.inv(K)


def warp_to_crop(image: np.ndarray, H: np.ndarray, size: int, nearest: bool = False):
    """``image`` seen by the crop camera (H from :func:`crop_homography`).

    Downscaling more than 1.5x blurs first, since warpPerspective has no area filter.
    """
    scale = np.sqrt(abs(np.linalg.det(H[:2, :2] / H[2, 2])))
    src = image
    if not nearest and scale < 1 / 1.5:
        src = cv2.GaussianBlur(image, (0, 0), 0.5 / scale)
    flags = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpPerspective(src, H, (size, size), flags=flags, borderMode=cv2.BORDER_CONSTANT)


def patch_valid(mask: np.ndarray) -> np.ndarray:
    """(G, G) bool: patches whose four central pixels are all on the object."""
    g = mask.shape[0] // PATCH_SIZE
    c = PATCH_SIZE // 2
    m = mask[: g * PATCH_SIZE, : g * PATCH_SIZE].reshape(g, PATCH_SIZE, g, PATCH_SIZE)
    return m[:, c - 1 : c + 1, :, c - 1 : c + 1].all(axis=(1, 3))


def patch_centres_px(size: int) -> np.ndarray:
    """(G, G, 2) pixel coordinates (x, y) of the patch centres of a crop."""
    c = PATCH_SIZE * np.arange(size // PATCH_SIZE) + (PATCH_SIZE - 1) / 2.0
    y, x = np.meshgrid(c, c, indexing="ij")
    return np.stack([x, y], axis=-1)


def patch_points(
    depth: np.ndarray, mask: np.ndarray, K: np.ndarray, T_obj2cam: np.ndarray, max_step: float
) -> tuple[np.ndarray, np.ndarray]:
    """Object-frame 3D points (G, G, 3) of the patch centres and which ones are valid.

    A patch is valid when its four central pixels are on the object and their depths differ
    by less than ``max_step`` meters (no depth edge through the centre).
    """
    g = depth.shape[0] // PATCH_SIZE
    c = PATCH_SIZE // 2
    d = depth[: g * PATCH_SIZE, : g * PATCH_SIZE].reshape(g, PATCH_SIZE, g, PATCH_SIZE)
    d = d[:, c - 1 : c + 1, :, c - 1 : c + 1].reshape(g, 2, g, 2).transpose(0, 2, 1, 3)
    d = d.reshape(g, g, 4)
    valid = patch_valid(mask) & (np.ptp(d, axis=-1) < max_step) & (d.min(axis=-1) > 0)
    uv = patch_centres_px(depth.shape[0]).reshape(-1, 2)
    pts_cam = pixel_rays(uv, K) * d.mean(axis=-1).reshape(-1, 1)
    R, t = T_obj2cam[:3, :3], T_obj2cam[:3, 3]
    return ((pts_cam - t) @ R).reshape(g, g, 3), valid


@dataclass
class Crop:
    """A query crop: RGB (S, S, 3), mask (S, S), and its camera (K, rotation from the frame's);
    ``in_frame`` marks the crop pixels that the frame covers (not beyond its edges)."""

    rgb: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    R_cam2crop: np.ndarray
    in_frame: np.ndarray


def query_crop(
    image: np.ndarray, mask: np.ndarray, K: np.ndarray, size: int, rel_pad: float
) -> Crop:
    """The frame seen by a crop camera framing the mask's box with ``rel_pad`` padding."""
    rays = pixel_rays(outline_pixels(mask), K)
    K_crop, R = crop_camera(rays, size, rel_pad)
    H = crop_homography(K, K_crop, R)
    rgb = warp_to_crop(image, H, size)
    crop_mask = warp_to_crop(mask.astype(np.uint8), H, size, nearest=True).astype(bool)
    frame = np.ones(mask.shape, np.uint8)
    in_frame = warp_to_crop(frame, H, size, nearest=True).astype(bool)
    return Crop(rgb, crop_mask, K_crop, R, in_frame)
