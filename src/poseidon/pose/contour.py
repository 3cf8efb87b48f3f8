"""Refinement of a monocular pose against the mask's outline (coarse_pose, after PnP)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from poseidon.pose.crops import Crop, pixel_rays


def _skew(v: np.ndarray) -> np.ndarray:
    """(N, 3, 3) cross-product matrices of (N, 3) vectors."""
    z = np.zeros(len(v))
    return np.stack(
        [
            np.stack([z, -v[:, 2], v[:, 1]], -1),
            np.stack([v[:, 2], z, -v[:, 0]], -1),
            np.stack([-v[:, 1], v[:, 0], z], -1),
        ],
        axis=1,
    )


def _exp_se3(xi: np.ndarray) -> np.ndarray:
    """4x4 transform of a twist (v, w): rotation by Rodrigues, translation v (first order)."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(xi[3:], np.float64))[0]
    T[:3, 3] = xi[:3]
    return T


def query_outline(crop: Crop, step_px: float = 3.0, floor_side_deg: float = 0.0) -> np.ndarray:
    """(N, 2) points along the crop mask's outline, about ``step_px`` apart.

    Left out: stretches where the mask meets the frame's edge (there the outline is the
    image's), and, with ``floor_side_deg`` > 0, where the outline faces down in the frame
    (outward normal within that angle of the frame's down direction): on a seafloor that is
    where the sediment cuts the object, so the model's outline need not pass there.
    """
    m = crop.mask.astype(np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    pts = np.concatenate([c.reshape(-1, 2) for c in contours])
    pts = pts[:: max(1, int(step_px))]
    inner = cv2.erode(crop.in_frame.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    keep = inner[pts[:, 1], pts[:, 0]]
    if floor_side_deg > 0:
        smooth = cv2.GaussianBlur(m.astype(np.float32), (0, 0), 3.0)
        out = -np.stack(
            [cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1)], -1
        )[pts[:, 1], pts[:, 0]]
        down = crop.R_cam2crop[:2, 1] / max(np.linalg.norm(crop.R_cam2crop[:2, 1]), 1e-9)
        cos = out @ down / np.maximum(np.linalg.norm(out, axis=1), 1e-9)
        keep &= cos < np.cos(np.radians(floor_side_deg))
    return pts[keep].astype(float)


class ContourRefiner:
    """Six-DoF refinement of a pose against the visible mask's outline (Gauss-Newton).

    Every outline point of the mask is pulled onto the rendered model's outline (distance
    along the model outline's normal, Tukey-weighted). Only mask-to-model distances count: the
    buried part of the model has no mask outline to answer to, and where the floor cuts the
    object the mask's outline lies inside the model, far from its outline, so the robust
    weights drop it. The floor is never needed; a visibility model would need it, and it is
    not known in the frame's camera until the burial stage.
    """

    def __init__(self, mesh, size: int, scale: float = 0.5):
        from poseidon.geometry.render import Renderer

        self.mesh = mesh
        self.scale = scale
        self.side = int(round(size * scale))
        self.renderer = Renderer(self.side, self.side)

    def close(self) -> None:
        """Release the renderer (pyrender's EGL teardown ends every live renderer: close last)."""
        self.renderer.close()

    def _outline(self, T: np.ndarray, K: np.ndarray):
        """Model outline at pose T: crop pixels (M, 2), unit normals (M, 2) and object-frame
        points (M, 3); None if the model is out of view."""
        s = self.scale
        Ks = K.copy()
        Ks[:2] *= s
        Ks[:2, 2] = (K[:2, 2] + 0.5) * s - 0.5
        depth = self.renderer.render([self.mesh], [T], Ks, color=False, masks=False).depth
        sil = (depth > 0).astype(np.uint8)
        contours, _ = cv2.findContours(sil, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            return None
        px, normals = [], []
        for c in contours:
            c = c.reshape(-1, 2)
            if len(c) < 5:
                continue
            tangent = np.roll(c, -2, axis=0) - np.roll(c, 2, axis=0)
            n = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1).astype(float)
            px.append(c)
            normals.append(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9))
        if not px:
            return None
        px, normals = np.concatenate(px), np.concatenate(normals)
        z = depth[px[:, 1], px[:, 0]]
        uv = (px + 0.5) / s - 0.5
        cam = pixel_rays(uv, K) * z[:, None]
        R, t = T[:3, :3], T[:3, 3]
        return uv, normals, (cam - t) @ R

    def refine(
        self,
        T0: np.ndarray,
        K: np.ndarray,
        targets: np.ndarray,
        n_iter: int = 8,
        sigma_px: float = 3.0,
    ) -> tuple[np.ndarray, float]:
        """(refined T_obj2crop, fit): fit is the mean robust weight of ``targets`` (mask outline
        points, crop pixels) at the refined pose, 1 when all lie on the model's outline."""
        T = np.asarray(T0, float).copy()
        if len(targets) < 10:
            return T, 0.0
        cutoff = 4.0 * sigma_px
        fit = 0.0
        for it in range(n_iter + 1):
            out = self._outline(T, K)
            if out is None:
                return np.asarray(T0, float), 0.0
            uv, normals, pts = out
            dist, idx = cKDTree(uv).query(targets)
            # Tukey weights: 1 on the model's outline, 0 from 4 sigma (the floor line).
            w = np.where(dist < cutoff, (1.0 - (dist / cutoff) ** 2) ** 2, 0.0)
            fit = float(w.mean())
            if it == n_iter:
                break
            n = normals[idx]
            # Signed distance along the model outline's normal.
            r = ((targets - uv[idx]) * n).sum(axis=1)
            if w.sum() < 10:
                break
            X = pts[idx] @ T[:3, :3].T + T[:3, 3]
            x, y, zc = X[:, 0], X[:, 1], X[:, 2]
            J_proj = np.zeros((len(X), 2, 3))
            J_proj[:, 0, 0] = K[0, 0] / zc
            J_proj[:, 0, 2] = -K[0, 0] * x / zc**2
            J_proj[:, 1, 1] = K[1, 1] / zc
            J_proj[:, 1, 2] = -K[1, 1] * y / zc**2
            J_pt = np.concatenate([np.repeat(np.eye(3)[None], len(X), 0), -_skew(X)], axis=2)
            J = np.einsum("ni,nij,njk->nk", n, J_proj, J_pt)
            A = (J * w[:, None]).T @ J
            b = (J * w[:, None]).T @ r
            A += 1e-3 * np.trace(A) / 6.0 * np.eye(6)
            step = np.linalg.solve(A, b)
            T = _exp_se3(step) @ T
            if np.linalg.norm(step[3:]) < 1e-3 and np.linalg.norm(step[:3]) < 1e-3 * T[2, 3]:
                n_iter = it + 1
        return T, fit
