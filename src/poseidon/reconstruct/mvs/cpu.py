"""CPU multi-view stereo: semi-global matching of rectified neighbour pairs, fused across views.

Every registered view is paired with the neighbours whose median triangulation angle over the
shared sparse points is closest to ``pair_angle_deg``; each pair is rectified (Fusiello's
construction: a common rotation whose x axis is the baseline), matched with OpenCV's
semi-global block matching over the disparity range the sparse points allow, and turned into a
depth map of the reference view; a view's pair maps are merged by majority around their median.
Fusion keeps a pixel's point only where the depth maps of at least ``min_consistent`` other
views agree with it (``depth_tol``, relative), which removes marine snow and mismatches,
averages the agreeing estimates, and marks the agreeing pixels as used so each surface point is
written once (from every ``pixel_step``-th row and column of the view that first sees it).
Normals come from the smoothed depth map.

SGM was chosen over plane sweeping because OpenCV's implementation is fast and robust on two
cores; pairs are small-baseline in survey clips, which rectifies well. On the evaluation clips
(benchmarks/eval_workflow.py) the depth noise of a weakly textured barrel 3-4 m away fell most
with more and wider pairs and a larger window (4 pairs at 10 deg, block 9; 2 at 6 deg, block 5
before); wider still (14 deg) loses coverage to occlusion, and matching upsampled frames did not
help.
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from poseidon.core.ply import PointCloud
from poseidon.reconstruct.mvs.base import DenseBackend, SparseModel, SparseView, load_sparse
from poseidon.reconstruct.mvs.rectify import Rectified


def scaled_view(view: SparseView, scale: float) -> SparseView:
    """The view with intrinsics for images resized by ``scale`` (pixel centres at integers)."""
    K = view.K.copy()
    K[:2, :2] *= scale
    K[:2, 2] = (K[:2, 2] + 0.5) * scale - 0.5
    w, h = round(view.width * scale), round(view.height * scale)
    return SparseView(view.name, K, view.R, view.t, w, h, view.point_idx)


def triangulation_angles(a: SparseView, b: SparseView, xyz: np.ndarray) -> np.ndarray:
    """Angle (rad) at each point between the rays to the two camera centres."""
    ra = a.center - xyz
    rb = b.center - xyz
    cos = np.sum(ra * rb, axis=1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def select_pairs(model: SparseModel, conf: dict) -> dict[int, list[int]]:
    """Stereo partner candidates of each view, best first: angle in range, closest to the
    target, enough shared points (a view uses the first ``pairs_per_view`` that rectify)."""
    sets = [set(v.point_idx.tolist()) for v in model.views]
    target = np.deg2rad(conf["pair_angle_deg"])
    lo, hi = np.deg2rad(conf["min_angle_deg"]), np.deg2rad(conf["max_angle_deg"])
    pairs = {}
    for i, vi in enumerate(model.views):
        scored = []
        for j, vj in enumerate(model.views):
            shared = sets[i] & sets[j]
            if j == i or len(shared) < conf["min_shared_points"]:
                continue
            angle = float(np.median(triangulation_angles(vi, vj, model.xyz[list(shared)])))
            if lo <= angle <= hi:
                scored.append((abs(angle - target), j))
        pairs[i] = [j for _, j in sorted(scored)]
    return pairs


def neighbours(model: SparseModel, count: int) -> dict[int, list[int]]:
    """The ``count`` views sharing the most sparse points with each view."""
    sets = [set(v.point_idx.tolist()) for v in model.views]
    out = {}
    for i in range(len(sets)):
        shared = [(len(sets[i] & sets[j]), j) for j in range(len(sets)) if j != i]
        out[i] = [j for n, j in sorted(shared, reverse=True)[:count] if n > 0]
    return out


def _sgbm(conf: dict, min_disp: int, num_disp: int) -> cv2.StereoSGBM:
    bs = conf["block_size"]
    return cv2.StereoSGBM_create(
        minDisparity=min_disp,
        numDisparities=num_disp,
        blockSize=bs,
        P1=8 * bs * bs,
        P2=32 * bs * bs,
        disp12MaxDiff=1,
        preFilterCap=63,
        uniquenessRatio=conf["uniqueness_ratio"],
        speckleWindowSize=conf["speckle_window"],
        speckleRange=2,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )


def pair_depth(
    rect: Rectified, grey_a: np.ndarray, grey_b: np.ndarray, xyz: np.ndarray, conf: dict
) -> np.ndarray | None:
    """Depth map (z in camera a, 0 = none) of view a from its rectified pair with view b."""
    d = rect.disparity(xyz)
    d = d[np.isfinite(d)]
    if len(d) < 10:
        return None
    lo, hi = np.percentile(d, [1, 99])
    margin = conf["disparity_margin"] * (hi - lo) + 4.0
    min_disp = int(np.floor(lo - margin))
    num_disp = int(np.ceil((hi + margin - min_disp) / 16.0)) * 16
    if num_disp > conf["max_disparities"]:
        return None
    Ha, Hb = rect.homography("a"), rect.homography("b")
    ra = cv2.warpPerspective(grey_a, Ha, rect.size["a"], flags=cv2.INTER_LINEAR)
    rb = cv2.warpPerspective(grey_b, Hb, rect.size["b"], flags=cv2.INTER_LINEAR)
    width = max(ra.shape[1], rb.shape[1])
    ra = cv2.copyMakeBorder(ra, 0, 0, 0, width - ra.shape[1], cv2.BORDER_CONSTANT)
    rb = cv2.copyMakeBorder(rb, 0, 0, 0, width - rb.shape[1], cv2.BORDER_CONSTANT)
    disp = _sgbm(conf, min_disp, num_disp).compute(ra, rb).astype(np.float32) / 16.0
    disp[disp < min_disp] = np.nan
    h, w = grey_a.shape
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    q = cv2.perspectiveTransform(np.dstack([u, v]).reshape(-1, 1, 2), Ha).reshape(h, w, 2)
    # Rays of view a in the rectified frame: the rectified depth over the ray's z is view a's z.
    # Pixels whose ray points away from the rectified plane map to nothing.
    # Only the rays' z is needed; written out, not as an einsum over (H, W, 3), which is slow.
    M = rect.rotation(rect.a) @ np.linalg.inv(rect.a.K)
    ray_z = u * M[2, 0] + v * M[2, 1] + M[2, 2]
    q[ray_z <= 1e-6] = -1.0
    sampled = cv2.remap(disp, q[..., 0], q[..., 1], cv2.INTER_NEAREST, borderValue=np.nan)
    sampled -= rect.cx["a"] - rect.cx["b"]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = rect.f * rect.baseline / sampled / ray_z
    depth[~np.isfinite(depth) | ~(sampled > 0) | (depth < 0)] = 0.0
    return depth.astype(np.float32)


def valid_median(stack: np.ndarray, valid: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Per pixel, the median of the ``valid`` entries of a (P, H, W) stack (``n`` of them; NaN
    where none), as ``np.nanmedian`` gives it: sorted once, the middle one or the mean of the
    two middle ones. nanmedian is two orders of magnitude slower on a few maps, with a
    warning per empty pixel. Two maps (the default ``pairs_per_view``) need no sort: the
    middle ones are the smaller and the larger valid entry."""
    if len(stack) <= 2:
        lo = np.where(valid, stack, np.inf).min(axis=0)
        hi = np.where(valid, stack, -np.inf).max(axis=0)
    else:
        ordered = np.sort(np.where(valid, stack, np.inf), axis=0)
        lo = np.take_along_axis(ordered, np.maximum(n - 1, 0)[None] // 2, axis=0)[0]
        hi = np.take_along_axis(ordered, (n // 2)[None], axis=0)[0]
    with np.errstate(invalid="ignore"):  # inf - inf where no entry is valid: masked below
        med = np.where(n % 2 == 1, lo, (lo + hi) / 2)
    return np.where(n > 0, med, np.nan).astype(stack.dtype)


def merge_depths(depths: list[np.ndarray], tol: float) -> np.ndarray:
    """One depth map from a view's pairs: at each pixel the mean of the estimates within ``tol``
    (relative) of their median, kept where they are at least half of the estimates there."""
    stack = np.stack(depths)
    valid = stack > 0
    n = valid.sum(axis=0)
    med = valid_median(stack, valid, n)
    with np.errstate(invalid="ignore"):
        inlier = valid & (np.abs(stack - med) <= tol * med)
    k = inlier.sum(axis=0)
    mean = np.where(inlier, stack, 0.0).sum(axis=0) / np.maximum(k, 1)
    mean[(k == 0) | (2 * k < n)] = 0.0
    return mean.astype(np.float32)


def trim_near_side(depth: np.ndarray, radius: int, jump: float) -> np.ndarray:
    """``depth`` without the pixels within ``radius`` of a surface farther by more than
    ``jump`` (relative): block matching bleeds a near surface's depth by about half its window
    onto the background beside its outline. 0: unchanged."""
    if radius <= 0:
        return depth
    far = cv2.dilate(depth, np.ones((2 * radius + 1, 2 * radius + 1), np.uint8))
    return np.where(far > (1.0 + jump) * depth, 0.0, depth).astype(depth.dtype)


def backproject(view: SparseView, depth: np.ndarray, ij: np.ndarray) -> np.ndarray:
    """World points of pixels ``ij`` (N, 2: column, row) at their depth.

    Products with 3x3 rotations use einsum: BLAS threads on them crawl on a busy shared CPU.
    """
    z = depth[ij[:, 1], ij[:, 0]].astype(float)
    cam = np.column_stack([(ij - view.K[:2, 2]) / np.diag(view.K)[:2] * z[:, None], z])
    return np.einsum("nj,jk->nk", cam - view.t, view.R)


def depth_normals(view: SparseView, depth: np.ndarray, ij: np.ndarray, step: int = 2):
    """(N, 3) world normals at pixels ``ij`` (column, row) from the box-smoothed depth map,
    facing the camera: central differences ``step`` px away (wrapping at the borders).
    Only the fused pixels are differenced, a few percent of the map."""
    valid = (depth > 0).astype(np.float32)
    k = (2 * step + 1,) * 2
    den = cv2.boxFilter(valid, -1, k, normalize=False)
    smooth = cv2.boxFilter(depth * valid, -1, k, normalize=False) / np.maximum(den, 1e-6)
    h, w = depth.shape
    col, row = ij[:, 0], ij[:, 1]

    def point(c, r):
        u, v = c.astype(np.float32), r.astype(np.float32)
        z = smooth[r, c]
        x = (u - view.K[0, 2]) / view.K[0, 0] * z
        y = (v - view.K[1, 2]) / view.K[1, 1] * z
        return np.column_stack([x, y, z.astype(x.dtype)])

    du = point((col + step) % w, row) - point((col - step) % w, row)
    dv = point(col, (row + step) % h) - point(col, (row - step) % h)
    n = np.cross(du, dv)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    n[np.sum(n * point(col, row), axis=1) > 0] *= -1.0
    return np.einsum("nj,jk->nk", n, view.R)


def reproject(X: np.ndarray, vj: SparseView, depth_j: np.ndarray, tol: float):
    """Pixels ``px`` of world points ``X`` in view ``vj`` and where its depth map agrees with
    their depth there (within ``tol``, relative): ``ok``."""
    cam = np.einsum("nj,kj->nk", X, vj.R) + vj.t
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = cam[:, :2] / z[:, None] * np.diag(vj.K)[:2] + vj.K[:2, 2]
    px = np.round(uv).astype(np.int64)
    ok = (z > 0) & (px[:, 0] >= 0) & (px[:, 0] < vj.width)
    ok &= (px[:, 1] >= 0) & (px[:, 1] < vj.height)
    dj = np.zeros(len(X), np.float32)
    dj[ok] = depth_j[px[ok, 1], px[ok, 0]]
    ok &= (dj > 0) & (np.abs(dj - z) < tol * z)
    return px, ok


def fuse(
    views: list[SparseView],
    depths: list[np.ndarray],
    colors: list[np.ndarray],
    near: dict[int, list[int]],
    conf: dict,
    workers: int = 1,
) -> PointCloud:
    """Geometrically consistent points of all depth maps, each surface pixel once. A view's
    neighbours are checked on ``workers`` threads and summed in their order: the same cloud
    on any number of threads."""
    used = [np.zeros(d.shape, bool) for d in depths]
    pts, cols, nors = [], [], []
    tol, step = conf["depth_tol"], conf["pixel_step"]
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for i, view in enumerate(views):
            seeds = np.zeros(depths[i].shape, bool)
            seeds[::step, ::step] = True
            rows, columns = np.nonzero(seeds & (depths[i] > 0) & ~used[i])
            ij = np.column_stack([columns, rows])
            if len(ij) == 0:
                continue
            X = backproject(view, depths[i], ij)
            total = X.copy()
            count = np.zeros(len(X), np.int32)
            hits = []

            def check(j, X=X):
                px, ok = reproject(X, views[j], depths[j], tol)
                return j, px, ok, backproject(views[j], depths[j], px[ok]) if ok.any() else None

            for j, px, ok, Xj in pool.map(check, near[i]):
                if Xj is not None:
                    total[ok] += Xj
                    count[ok] += 1
                    hits.append((j, px, ok))
            keep = count >= conf["min_consistent"]
            for j, px, ok in hits:
                sel = ok & keep
                used[j][px[sel, 1], px[sel, 0]] = True
            ij = ij[keep]
            pts.append(total[keep] / (count[keep, None] + 1))
            cols.append(colors[i][ij[:, 1], ij[:, 0], ::-1])
            nors.append(depth_normals(view, depths[i], ij).astype(np.float32))
    if not pts:
        return PointCloud(
            np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros((0, 3), np.float32)
        )
    return PointCloud(np.concatenate(pts), np.concatenate(cols), np.concatenate(nors))


class CpuMvs(DenseBackend):
    """Rectified-pair SGM depth maps fused with a geometric consistency check (CPU)."""

    name = "cpu"
    default_conf = {
        "max_image_size": 960,
        "pair_angle_deg": 10.0,
        "min_angle_deg": 2.0,
        "max_angle_deg": 20.0,
        "pairs_per_view": 2,
        "min_shared_points": 30,
        "block_size": 9,
        "uniqueness_ratio": 10,
        "speckle_window": 100,
        "disparity_margin": 0.25,
        "max_disparities": 512,
        "max_rectified_growth": 4.0,
        "consistency_views": 8,
        "min_consistent": 2,
        "depth_tol": 0.01,
        "edge_trim_px": 6,
        "edge_jump": 0.05,
        "pixel_step": 2,
        "clahe_clip": 2.0,
        "num_threads": -1,
    }

    def _images(self, views: list[SparseView], image_dir: Path, scale: float, pool):
        """(greys, colours) of ``views`` at ``scale``, decoded on ``pool``'s threads (OpenCV
        releases the GIL; decoding was a tenth of the stage on one thread)."""
        clip = self.conf["clahe_clip"]

        def load(v: SparseView):
            path = Path(image_dir) / v.name
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is None:
                raise ValueError(f"{path}: cannot be decoded as an image")
            if scale != 1.0:
                img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            # A CLAHE object per frame: one object is not safe to share between threads.
            return (cv2.createCLAHE(clip, (8, 8)).apply(grey) if clip else grey), img

        loaded = list(pool.map(load, views))
        return [g for g, _ in loaded], [c for _, c in loaded]

    def reconstruct(self, sfm_dir: Path, image_dir: Path, work_dir: Path) -> PointCloud:
        threads = cv2.getNumThreads()  # process-wide: restored for whoever calls next
        try:
            return self._reconstruct(sfm_dir, image_dir)
        finally:
            cv2.setNumThreads(threads)

    def _reconstruct(self, sfm_dir: Path, image_dir: Path) -> PointCloud:
        conf = self.conf
        if conf["num_threads"] > 0:
            cv2.setNumThreads(conf["num_threads"])
        model = load_sparse(sfm_dir)
        first = model.views[0]
        scale = min(1.0, conf["max_image_size"] / max(first.width, first.height))
        views = [scaled_view(v, scale) for v in model.views]
        model = SparseModel(views, model.xyz)
        workers = max(1, conf["num_threads"] if conf["num_threads"] > 0 else os.cpu_count() or 1)
        if workers > 1:
            cv2.setNumThreads(1)  # one view per thread: OpenCV's SGBM barely uses a second one
        with ThreadPoolExecutor(max_workers=workers) as pool:
            greys, colors = self._images(views, image_dir, scale, pool)
            pairs = select_pairs(model, conf)
            done = list(
                pool.map(lambda i: self.view_depth(i, model, pairs[i], greys), range(len(views)))
            )
        depths = [d for d, _, _ in done]
        self.info = {
            "pairs": sum(n for _, n, _ in done),
            "skipped_pairs": [pair for _, _, skipped in done for pair in skipped],
        }
        near = neighbours(model, conf["consistency_views"])
        return fuse(views, depths, colors, near, conf, workers)

    def view_depth(
        self, i: int, model: SparseModel, candidates: list[int], greys: list[np.ndarray]
    ) -> tuple[np.ndarray, int, list]:
        """Depth map of view ``i`` merged from its first ``pairs_per_view`` partners among
        ``candidates`` that rectify and match, the pairs used, and the pairs skipped (logged).
        Views are independent: :meth:`reconstruct` runs them on ``num_threads`` threads (OpenCV
        and numpy release the GIL), which changes no depth."""
        conf, view = self.conf, model.views[i]
        maps, skipped = [], []
        for j in candidates:
            if len(maps) == conf["pairs_per_view"]:
                break
            other = model.views[j]
            xyz = model.xyz[np.intersect1d(view.point_idx, other.point_idx)]
            rect = Rectified(view, other, conf["max_rectified_growth"], xyz)
            d = pair_depth(rect, greys[i], greys[j], xyz, conf) if rect.ok else None
            if d is None:
                why = rect.why or "no disparity range the sparse points allow"
                print(f"dense: pair {view.name} - {other.name} skipped: {why}", file=sys.stderr)
                skipped.append([view.name, other.name, why])
                continue
            maps.append(d)
        if not maps:
            return np.zeros((view.height, view.width), np.float32), 0, skipped
        merged = merge_depths(maps, conf["depth_tol"])
        return trim_near_side(merged, conf["edge_trim_px"], conf["edge_jump"]), len(maps), skipped
