"""The ``silhouette`` backend: patch descriptors from the mask's shape and the image's edges.

Offline stand-in for DINOv2 that needs no weights. Each 14x14 patch is described by what an
untextured render and a rusty, fouled, murky frame still share: where the patch sits in the
object's silhouette (the distance to the mask's edge along 16 directions, and its place in the
crop) and, with a smaller weight, a HOG-style histogram of edge directions around it (hoops,
rims, fins). The silhouette terms only see the mask, so they are blind to texture and
lighting but also to everything inside the outline: on real footage, where masks come from
SAM and the buried part truncates the outline, DINOv2 is the backend to use. This one exists
so the whole pipeline runs and is measured without a model hub.
"""

from __future__ import annotations

import cv2
import numpy as np

from poseidon.pose.features.base import PATCH_SIZE, FeatureExtractor


def _unit(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=axis, keepdims=True), 1e-9)


def patch_centres(side: int) -> np.ndarray:
    """(G,) pixel coordinate of the patch centres along one axis of a crop of ``side`` px."""
    return PATCH_SIZE * np.arange(side // PATCH_SIZE) + (PATCH_SIZE - 1) / 2.0


def ray_lengths(mask: np.ndarray, n_rays: int) -> np.ndarray:
    """(G, G, n_rays) distance in pixels from each patch centre to the mask's edge.

    Directions are ``2 pi k / n_rays`` (x right, y down); a patch centre off the mask has 0,
    and outside the crop counts as background. The mask is rotated so that each pair of
    opposite directions runs along the rows, where the next background pixel is a running
    minimum: exact to about two pixels (the mask is halved first), and fast.
    """
    if n_rays % 2:
        raise ValueError(f"n_rays must be even, got {n_rays}")
    side = mask.shape[0]
    small = cv2.resize(mask.astype(np.float32), (side // 2,) * 2, interpolation=cv2.INTER_AREA)
    small = (small >= 0.5).astype(np.uint8)
    n = small.shape[0]
    canvas = int(np.ceil(n * np.sqrt(2.0))) + 4
    c, c2 = (n - 1) / 2.0, (canvas - 1) / 2.0
    g = side // PATCH_SIZE
    cy, cx = np.meshgrid(patch_centres(side), patch_centres(side), indexing="ij")
    p = np.stack([cx.ravel(), cy.ravel()], axis=1) / 2.0 - 0.25 - c
    col = np.arange(canvas)
    out = np.zeros((g * g, n_rays))
    half = n_rays // 2
    for k in range(half):
        a = 2.0 * np.pi * k / n_rays
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        # Destination (rotated) pixel q maps to source c + R (q - c2): +x becomes direction a.
        M = np.hstack([R, (c - R @ [c2, c2])[:, None]])
        rot = cv2.warpAffine(
            small, M, (canvas, canvas), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP
        )
        empty = rot == 0
        nxt = np.minimum.accumulate(np.where(empty, col, canvas)[:, ::-1], axis=1)[:, ::-1]
        prv = np.maximum.accumulate(np.where(empty, col, -1), axis=1)
        q = p @ R + c2
        xi = np.clip(np.round(q[:, 0]).astype(int), 0, canvas - 1)
        yi = np.clip(np.round(q[:, 1]).astype(int), 0, canvas - 1)
        out[:, k] = nxt[yi, xi] - q[:, 0] - 0.5
        out[:, k + half] = q[:, 0] - prv[yi, xi] - 0.5
    inside = small[
        np.clip(np.round(p[:, 1] + c).astype(int), 0, n - 1),
        np.clip(np.round(p[:, 0] + c).astype(int), 0, n - 1),
    ]
    out = np.where(inside[:, None] > 0, np.maximum(out, 0.0), 0.0)
    return 2.0 * out.reshape(g, g, n_rays)


def edge_histograms(gray: np.ndarray, weight: np.ndarray, n_bins: int) -> np.ndarray:
    """(G, G, 9 * n_bins) unsigned gradient-direction histograms of the 3x3 cells around each
    patch, each block L2-normalised, clipped at 0.2 and normalised again (HOG's L2-Hys)."""
    side = gray.shape[0]
    g = side // PATCH_SIZE
    smooth = cv2.GaussianBlur(gray, (0, 0), 1.5)
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    mag = np.hypot(gx, gy) * weight
    pos = (np.arctan2(gy, gx) % np.pi) / np.pi * n_bins - 0.5
    lo = np.floor(pos).astype(int)
    hi_w = pos - lo
    n = g * PATCH_SIZE
    cell = np.arange(n) // PATCH_SIZE
    cell_id = (cell[:, None] * g + cell[None, :]) * n_bins
    mag, lo, hi_w = mag[:n, :n], lo[:n, :n], hi_w[:n, :n]
    hist = np.zeros(g * g * n_bins)
    for b, w in ((lo % n_bins, 1.0 - hi_w), ((lo + 1) % n_bins, hi_w)):
        hist += np.bincount((cell_id + b).ravel(), (mag * w).ravel(), minlength=hist.size)
    hist = hist.reshape(g, g, n_bins)
    padded = np.pad(hist, ((1, 1), (1, 1), (0, 0)))
    blocks = np.concatenate(
        [padded[i : i + g, j : j + g] for i in range(3) for j in range(3)], axis=-1
    )
    blocks = np.minimum(_unit(blocks), 0.2)
    return _unit(blocks)


class Silhouette(FeatureExtractor):
    """Mask-shape and edge-direction descriptors; no weights, CPU only, deterministic."""

    name = "silhouette"
    default_conf = {
        # Directions along which the distance to the mask's edge is measured.
        "n_rays": 16,
        # Orientation bins of the edge histograms.
        "n_bins": 8,
        # Weights of the three parts: edge distances, place in the crop, edge directions.
        "w_rays": 1.0,
        "w_position": 0.5,
        "w_edges": 0.3,
        # Edges closer than this to the mask's outline are left out (pixels of the crop):
        # the outline is the rays' job, and its contrast differs between renders and frames.
        "edge_margin_px": 4,
    }

    @property
    def dim(self) -> int:
        return self.conf["n_rays"] + 2 + 9 * self.conf["n_bins"]

    def _describe(self, images: np.ndarray, masks: np.ndarray) -> np.ndarray:
        return np.stack([self._one(im, m) for im, m in zip(images, masks, strict=True)])

    def _one(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        c = self.conf
        side = mask.shape[0]
        rays = ray_lengths(mask, c["n_rays"]) / side
        centres = (patch_centres(side) - (side - 1) / 2.0) / side
        py, px = np.meshgrid(centres, centres, indexing="ij")
        position = np.stack([px, py], axis=-1)
        gray = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
        margin = int(c["edge_margin_px"])
        inner = mask.astype(np.uint8)
        if margin > 0:
            inner = cv2.erode(inner, np.ones((2 * margin + 1,) * 2, np.uint8))
        edges = edge_histograms(gray, inner.astype(np.float32), c["n_bins"])
        return np.concatenate(
            [c["w_rays"] * rays, c["w_position"] * position, c["w_edges"] * edges], axis=-1
        )
