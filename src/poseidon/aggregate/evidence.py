"""Evidence about how far to trust one object's burial depth (the ``evidence`` of burial.json).

Each measure looks at one way the estimate can fail: the frames' hypotheses disagree on the
depth, ICP moved the object away from where the monocular poses put it, the floor around the
object is sparse or rough, the scale is poorly pinned, or the posed CAD does not explain the
object cloud, or the object in the cloud is not the CAD's size (the scale is wrong).
:mod:`poseidon.aggregate.confidence` turns them into a score and a flag.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from poseidon.aggregate.measures import burial_depth
from poseidon.geometry.distance import surface_distance
from poseidon.geometry.transforms import apply, invert


def robust_std(values: np.ndarray) -> float:
    """1.4826 times the median absolute deviation: the std of a normal sample, not pulled by
    a few wild values. 0 for fewer than two values."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return 0.0
    return float(1.4826 * np.median(np.abs(v - np.median(v))))


def half_sample_mode(values: np.ndarray) -> float:
    """The densest value of a sample (Bickel's half-sample mode): the shortest interval that
    holds half of the values, then the shortest holding half of those, down to three. Unlike
    the median it stays on the peak of a skewed sample (a cloud whose bias puts a long tail of
    points on one side of the surface)."""
    x = np.sort(np.asarray(values, dtype=float))
    while len(x) > 3:
        h = (len(x) + 1) // 2
        i = int(np.argmin(x[h - 1 :] - x[: len(x) - h + 1]))
        x = x[i : i + h]
    return float(x.mean()) if len(x) else 0.0


def outward_noise(depth_out: np.ndarray) -> float:
    """The noise of a cloud about a surface whose bias can only put points behind it: the std
    of a normal whose outer half the points beyond the depths' densest value
    (:func:`half_sample_mode`) are, from their median distance to it (0.6745 std for a
    half-normal). Measured from the peak, not from the surface, it does not grow where the
    surface is off the cloud. 0 where there are no depths."""
    d = np.asarray(depth_out, dtype=float)
    if not len(d):
        return 0.0
    mode = half_sample_mode(d)
    out = d[d > mode] - mode
    return float(np.median(out) / 0.6745) if len(out) else 0.0


def hypothesis_depths(
    vertices: np.ndarray, poses: np.ndarray, T_floor2world: np.ndarray
) -> np.ndarray:
    """Burial depth (m) of the CAD at each pose ``T_obj2world`` (N, 4, 4) under one floor."""
    T_w2f = invert(T_floor2world)
    return np.array([burial_depth(vertices, T_w2f @ T) for T in poses])


def frame_groups(frames: list) -> list[np.ndarray]:
    """Indices of the values of each frame, in the order frames first appear."""
    groups: dict = {}
    for k, f in enumerate(frames):
        groups.setdefault(f, []).append(k)
    return [np.array(g) for g in groups.values()]


def frame_bootstrap(values: np.ndarray, frames: list, n: int = 200, seed: int = 0) -> np.ndarray:
    """Means of ``values`` over ``n`` resamplings of their frames with replacement.

    Hypotheses of one frame share its camera and image, so frames, not hypotheses, are the
    independent draws.
    """
    values = np.asarray(values, dtype=float)
    index = frame_groups(frames)
    rng = np.random.default_rng(seed)
    out = np.empty(n)
    for i in range(n):
        pick = rng.integers(0, len(index), len(index))
        out[i] = values[np.concatenate([index[p] for p in pick])].mean()
    return out


def floor_coverage(
    floor_floor: np.ndarray, footprint_radius: float, radius: float, sectors: int = 12
) -> float:
    """Fraction of ``sectors`` angular sectors around the object that hold floor points.

    ``floor_floor``: plane-inlier floor points in the floor frame (object below the origin).
    Only points between the object's footprint and ``radius`` count; a sector needs at least
    5 of them. A plane seen on one side only is extrapolated under the object.
    """
    p = np.asarray(floor_floor, dtype=float)
    r = np.hypot(p[:, 0], p[:, 1])
    sel = p[(r > footprint_radius) & (r < radius)]
    if not len(sel):
        return 0.0
    angle = np.arctan2(sel[:, 1], sel[:, 0])
    counts = np.bincount(
        np.floor((angle + np.pi) / (2 * np.pi) * sectors).astype(int) % sectors,
        minlength=sectors,
    )
    return float(np.mean(counts >= 5))


def upper_half(heights: np.ndarray, min_points: int = 50) -> np.ndarray:
    """Which cloud points lie above half the cloud's height over the floor (its 99th
    percentile, so that a few stray points do not set it); every point where fewer than
    ``min_points`` would, or the cloud does not rise above the floor."""
    h = np.asarray(heights, dtype=float)
    top = float(np.quantile(h, 0.99)) if len(h) else 0.0
    upper = h > 0.5 * top
    if top <= 0 or upper.sum() < min_points:
        return np.ones(len(h), bool)
    return upper


def cloud_support(
    mesh_obj,
    surface_obj: np.ndarray,
    T_obj2world: np.ndarray,
    cloud: np.ndarray,
    T_floor2world: np.ndarray,
    tolerance: float,
) -> dict:
    """How well the posed CAD and the object cloud explain each other.

    ``cad_seen_fraction``: of the CAD surface samples ``surface_obj`` above the floor, those
    with a cloud point within ``tolerance`` (the part of the object the cloud pins down);
    ``cloud_fit_fraction``: of the cloud points, those within ``tolerance`` of the posed CAD
    surface (``mesh_obj``, a trimesh in the object frame; the exact distance, not the one to
    the samples, whose spacing grows with the CAD's area and took a right pose on a drum for
    a poor one); ``cloud_fit_rmse_m``: RMS distance of those fitting points;
    ``cloud_fit_fraction_upper``: the same share over the cloud points in the upper half of
    the cloud's height above the floor (:func:`upper_half`), where only the object can be:
    near its base the segmentation takes in floor and sediment, which no pose explains.
    """
    if len(cloud) == 0:
        return {
            "cad_seen_fraction": 0.0,
            "cloud_fit_fraction": 0.0,
            "cloud_fit_fraction_upper": 0.0,
            "cloud_fit_rmse_m": None,
        }
    W2F = invert(T_floor2world)
    posed = apply(T_obj2world, surface_obj)
    above = apply(W2F, posed)[:, 2] > 0
    d_cad, _ = cKDTree(cloud).query(posed[above]) if above.any() else (np.zeros(0), None)
    posed_mesh = trimesh.Trimesh(
        apply(T_obj2world, mesh_obj.vertices), mesh_obj.faces, process=False
    )
    d_cloud = surface_distance(cloud, [posed_mesh])
    fit = d_cloud < tolerance
    return {
        "cad_seen_fraction": float(np.mean(d_cad < tolerance)) if len(d_cad) else 0.0,
        "cloud_fit_fraction": float(fit.mean()),
        "cloud_fit_fraction_upper": float(fit[upper_half(apply(W2F, cloud)[:, 2])].mean()),
        "cloud_fit_rmse_m": float(np.sqrt(np.mean(d_cloud[fit] ** 2))) if fit.any() else None,
    }


def cloud_similarity(
    surface_obj: np.ndarray,
    T_obj2world: np.ndarray,
    cloud: np.ndarray,
    rounds: int = 300,
    trim: float = 3.0,
    max_points: int = 5000,
    seed: int = 0,
    tol: float = 1e-6,
    normals_obj: np.ndarray | None = None,
    inside_m: float | None = None,
    min_kept: float = 0.5,
    tail_sigmas: float = 0.0,
    min_tail: float = 0.03,
    report: dict | None = None,
) -> tuple[float, np.ndarray, np.ndarray] | None:
    """The similarity ``x -> k R x + t`` (world to world) that best puts the posed CAD
    surface samples on the cloud points, from the final pose: ``(k, R, t)``. Each round pairs
    every cloud point with its nearest posed sample, keeps the pairs within ``trim`` robust
    standard deviations (1.4826 MAD) of the median distance, and solves the similarity in
    closed form (scipy's ``align_vectors``, then Umeyama's scale), until the scale and the
    shift change by less than ``tol`` (at most ``rounds`` rounds).

    ``k`` is the object's size in the scaled cloud over its CAD size: the CAD is metric, so
    where the scale stage got the scale wrong the object cloud is too big or too small for
    it, by that error. The CAD, not the noisy cloud, is the side that is scaled: scaling the
    cloud onto the CAD shrinks it round after round (its noise pulls the least-squares scale
    down). The trim is robust because the floor the segmentation leaves in the cloud widens
    a mean-and-std cut until it keeps that floor, which then stretches the CAD over it. The
    scale converges slowly (a one-sided view trades it against the shift): after 20 rounds a
    10 % error shows as 7 %. Pass dense samples (their spacing biases ``k`` low). The cloud is
    thinned to ``max_points`` (seeded); None where it has fewer than 50 points.

    With ``normals_obj`` (the samples' outward normals) and ``inside_m``, the fit goes on
    from there leaving out, each round, the pairs whose cloud point lies more than
    ``inside_m`` inside the resized CAD (:func:`_fit_similarity`). Stereo reconstructs weakly
    textured, curved surfaces behind themselves under a lamp that moves with the camera (its
    shading moves over the surface as a highlight does), never in front: on the synthetic
    dives half of a depth charge's cloud lay 2-9 cm inside it, which shrank the CAD 7-11 %.
    Leaving out points behind the surface can only move it out: where the one-sided fit comes
    out smaller than the symmetric one, it has slid elsewhere (a thin rocket mostly buried,
    off 9 -> 17 cm), and where it keeps fewer than ``min_kept`` of the points the outward noise
    has pushed the CAD off the cloud. Either way the symmetric fit is returned.

    With ``tail_sigmas`` too, the one-sided fit is kept only where it shows the bias it is
    for: at least ``min_tail`` of the points more than ``tail_sigmas`` of the cloud's noise
    inside the CAD (:func:`_inner_tail`). Without a bias the cut only takes the inner half of
    the noise's tail away and grows the CAD: 5 % on an unbiased synthetic depth charge with
    2 cm of noise, 10.7 % on hard synthetic seed 14's (+0.1 % symmetric; 1.3 % of its points
    beyond three sigmas, against 5-13 % on the normal dives' biased depth charges and 12-24 %
    on a synthetic cloud with 55 % of its side 2-9 cm inside; unbiased: at most 2.2 %).

    ``report``, where given, is filled with which fit was returned and why: ``fit``
    (``"symmetric"``, ``"one_sided"`` or None under 50 points), ``why``, and as far as they
    were computed ``symmetric_ratio``, ``one_sided_ratio``, ``kept_fraction`` (the share of
    the points the one-sided fit kept) and ``inner_tail`` (:func:`_inner_tail`).
    """
    report = {} if report is None else report
    cloud = np.asarray(cloud, dtype=float)
    if len(cloud) < 50:
        report.update(fit=None, why=f"{len(cloud)} cloud points, under 50")
        return None
    if len(cloud) > max_points:
        cloud = cloud[np.random.default_rng(seed).choice(len(cloud), max_points, replace=False)]
    posed = apply(T_obj2world, surface_obj)
    tree = cKDTree(posed)
    start = (1.0, np.eye(3), np.zeros(3))
    symmetric, _ = _fit_similarity(tree, posed, None, cloud, start, rounds, trim, tol, None)
    report.update(fit="symmetric", symmetric_ratio=symmetric[0])
    if normals_obj is None or inside_m is None:
        report["why"] = "one-sided fit not asked for"
        return symmetric
    normals = np.asarray(normals_obj, dtype=float) @ np.asarray(T_obj2world)[:3, :3].T
    one_sided, kept = _fit_similarity(
        tree, posed, normals, cloud, symmetric, rounds, trim, tol, inside_m
    )
    report.update(one_sided_ratio=one_sided[0], kept_fraction=kept)
    if kept < min_kept:
        report["why"] = f"the one-sided fit kept {kept:.2f} of the points, under {min_kept}"
        return symmetric
    if one_sided[0] < symmetric[0]:
        report["why"] = "the one-sided fit came out smaller than the symmetric one"
        return symmetric
    if tail_sigmas:
        tail = _inner_tail(tree, posed, normals, cloud, one_sided, trim, inside_m, tail_sigmas)
        report["inner_tail"] = tail
        if tail < min_tail:
            report["why"] = (
                f"{tail:.3f} of the points beyond {tail_sigmas:g} noise sigmas inside the "
                f"CAD, under {min_tail}: no stereo bias to leave out"
            )
            return symmetric
    report.update(fit="one_sided", why=f"points more than {inside_m} m inside the CAD left out")
    return one_sided


def _inner_tail(tree, posed, normals, cloud, similarity, trim, inside_m, sigmas):
    """The share of the trimmed cloud points that lie more than ``sigmas`` times the cloud's
    noise (:func:`outward_noise`), and at least ``inside_m``, inside the CAD resized by
    ``similarity``: the bias a one-sided fit leaves out, where noise alone puts 0.1 % (three
    sigmas)."""
    _, keep, depth_out = _pairs(tree, posed, normals, cloud, similarity, trim)
    depth = depth_out[keep]
    return float(np.mean(depth < -max(inside_m, sigmas * outward_noise(depth))))


def _fit_similarity(tree, posed, normals, cloud, start, rounds, trim, tol, inside_m):
    """The rounds of :func:`cloud_similarity` from ``start`` = (k, R, t); ``inside_m`` None:
    symmetric. Returns ((k, R, t), the share of the cloud points the last round kept)."""
    s, R, t = start
    keep = np.ones(len(cloud), bool)
    for _ in range(rounds):
        idx, keep, depth_out = _pairs(tree, posed, normals, cloud, (s, R, t), trim)
        if inside_m is not None:
            keep &= depth_out >= -inside_m
        a, b = posed[idx[keep]], cloud[keep]
        a_c, b_c = a - a.mean(axis=0), b - b.mean(axis=0)
        R = Rotation.align_vectors(b_c, a_c)[0].as_matrix()
        s_new = float(np.sum(b_c * (a_c @ R.T)) / np.sum(a_c**2))
        t_new = b.mean(axis=0) - s_new * R @ a.mean(axis=0)
        done = abs(s_new - s) < tol * s and np.linalg.norm(t_new - t) < tol
        s, t = s_new, t_new
        if done:
            break
    return (s, R, t), float(keep.mean())


def _pairs(tree, posed, normals, cloud, similarity, trim):
    """Each cloud point's nearest posed sample under ``similarity`` = (k, R, t): (its index,
    whether the trim keeps the pair, how far the point lies outside the resized CAD along the
    sample's normal; None without ``normals``)."""
    s, R, t = similarity
    # the cloud taken back through the similarity meets the posed CAD's fixed tree
    back = (cloud - t) @ R / s
    d, idx = tree.query(back)
    keep = d <= np.median(d) + trim * robust_std(d)
    depth_out = None if normals is None else s * np.sum((back - posed[idx]) * normals[idx], axis=1)
    return idx, keep, depth_out


def upright_slenderness(verts_obj: np.ndarray, T_obj2floor: np.ndarray) -> dict:
    """Height of the posed CAD above the floor over its widest horizontal extent there.

    The size correction and ICP pin an object's size by the extents the cloud sees whole,
    and the floor cuts the vertical one: a slender object standing on end (a rocket nose
    down) shows the cloud a top that is taller than anything horizontal, and a few per cent
    of size error on its narrow width moves the buried end by that much of its visible
    height. Every upright mousetrap of the synthetic dives (ratio 1.9-3.0) came out 6-23 cm
    off before the basin search (after it, 1.1-11 cm); lying objects and standing drums stay
    below 1.5."""
    up = apply(T_obj2floor, verts_obj)
    up = up[up[:, 2] > 0]
    if len(up) < 3:
        return {"visible_height_m": 0.0, "horizontal_extent_m": None, "upright_slenderness": None}
    xy = up[:, :2] - up[:, :2].mean(axis=0)
    axis = np.linalg.svd(xy, full_matrices=False)[2][0]
    extent = float(np.ptp(xy @ axis))
    height = float(up[:, 2].max())
    return {
        "visible_height_m": height,
        "horizontal_extent_m": extent,
        "upright_slenderness": height / extent if extent > 0 else None,
    }


def burial_evidence(
    mesh_vertices: np.ndarray,
    coat,
    surface: np.ndarray,
    pose: dict,
    scale: dict,
    T_floor2world: np.ndarray,
    floor_inliers_world: np.ndarray,
    cloud_object: np.ndarray,
    camera_centres: np.ndarray,
    depth: float,
    height: float,
    size_ratio: float | None,
    conf: dict,
) -> dict:
    """The evidence of one object (see docs/CONTRACTS.md, burial.json ``evidence``).

    ``mesh_vertices``: the bare CAD's; ``coat``: the CAD grown by the crust, as ICP fitted it
    (a trimesh), ``surface`` its surface samples (object frame); ``pose``/``scale``: pose.json
    and scale.json; clouds and cameras in the scaled world (m); ``depth``/``height``: the
    burial depth and oriented height of the posed CAD (before any size correction);
    ``size_ratio``: the ``k`` of :func:`cloud_similarity`. ``conf``: ``floor_radius_m``,
    ``support_tol_m``, ``bootstrap``, ``seed``. Also returns the frame-bootstrap std of the
    depth, used for the interval.
    """
    W2F = invert(T_floor2world)
    T_final = np.asarray(pose["T_obj2world"], dtype=float)
    hyps = [h for h in pose.get("hypotheses", []) if h["inlier"]]
    poses = np.array([h["T_refined"] or h["T_monocular"] for h in hyps], dtype=float)
    depths = hypothesis_depths(mesh_vertices, poses.reshape(-1, 4, 4), T_floor2world)
    boot = frame_bootstrap(depths, [h["key"][0] for h in hyps], conf["bootstrap"], conf["seed"])
    T_mono = np.asarray(pose.get("T_obj2world_monocular", T_final), dtype=float)
    posed = apply(W2F @ T_final, mesh_vertices)
    footprint = float(np.hypot(posed[:, 0], posed[:, 1]).max())
    floor_f = apply(W2F, floor_inliers_world)
    camera_height = float(np.median(apply(W2F, camera_centres)[:, 2]))
    refined = any(h["T_refined"] is not None for h in hyps)
    # with ICP the object sits on the (scaled) cloud: a scale error moves its visible top,
    # not the camera-to-floor distance, relative to the floor
    lever = max(height - depth, 0.0) if refined else camera_height
    s_rel = scale.get("s_rel_std")
    fits = [h["fit"] for h in hyps if h.get("fit") is not None]
    return {
        "n_inlier_hypotheses": len(hyps),
        "n_inlier_frames": len({h["key"][0] for h in hyps}),
        "depth_spread_m": robust_std(depths),
        "depth_bootstrap_std_m": float(np.std(boot)),
        "icp_depth_change_m": depth - burial_depth(mesh_vertices, W2F @ T_mono),
        "icp_refined": refined,
        "scale_inlier_fraction": scale.get("inlier_fraction"),
        "scale_residual_median_m": scale.get("residual_median_m"),
        "scale_rel_std": s_rel,
        "scale_depth_sigma_m": None if s_rel is None else s_rel * lever,
        "rotation_inlier_fraction": pose.get("inlier_fraction"),
        "rotation_spread_rad": pose.get("rotation_spread_rad"),
        "camera_height_m": camera_height,
        "floor_coverage": floor_coverage(floor_f, footprint + 0.05, conf["floor_radius_m"]),
        **cloud_support(coat, surface, T_final, cloud_object, T_floor2world, conf["support_tol_m"]),
        "cloud_size_ratio": size_ratio,
        "silhouette_fit_median": float(np.median(fits)) if fits else None,
    }
