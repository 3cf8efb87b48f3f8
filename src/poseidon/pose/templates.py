"""Template onboarding (FoundPose; paper section 3.8): RGB-D renders of the untextured CAD model
from a viewsphere, cropped like the queries, with patch descriptors and a retrieval index.

Every template is rendered straight into the virtual crop camera that a query would get: a
camera rotated to look through the centre of the object's box, with the focal length and
principal point that fit the box, padded, into the square crop. Templates and queries thus
share one crop geometry, and a template's pose in its crop camera is a pose in a real camera.

The folder ``<root>/<model>/<key>/`` holds one set; ``key`` hashes the parameters, the mesh
file and the code version, so that a changed parameter makes a new set and nothing else does.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np

from poseidon.core.io import read_json, write_json
from poseidon.geometry.render import Light, Renderer
from poseidon.inputs.cad import CadModel, load_registry, model_from_mesh
from poseidon.pose.features import BACKENDS, PATCH_SIZE, FeatureExtractor, load_extractor
from poseidon.pose.retrieval import Pca, TfIdf, build_tfidf, fit_pca, fit_vocabulary

TEMPLATES_VERSION = "1"
"""Bumped when renders or files change meaning, so older sets are rebuilt, not reused."""

default_conf = {
    # Camera directions on the viewsphere (Fibonacci lattice; FoundPose uses at least 57).
    "n_viewpoints": 57,
    # Rotations about the optical axis per direction (FoundPose: 14, every 25.7 degrees).
    "n_inplane": 14,
    # Side of the square crop in pixels (a multiple of the 14 px patch).
    "crop_size": 420,
    # Margin around the object's box, as a fraction of its larger side, on each side.
    "crop_rel_pad": 0.2,
    # Camera distance of the templates in object diameters (sets their perspective).
    "distance_diameters": 2.5,
    # Feature backend (poseidon.features); each backend's options sit under its own name.
    "backend": "dinov2",
    "dinov2": {},
    "silhouette": {},
    # PCA dimensions of the patch descriptors, visual words, and words per descriptor.
    "pca_components": 256,
    "n_words": 2048,
    "tfidf_k": 3,
    # Seed of the PCA/k-means subsampling and initialisation.
    "seed": 0,
}

# Directional lights in the camera frame (direction of travel): one along the optical axis
# and three oblique ones, so that no face of the untextured model is left flat.
LIGHTS = (
    Light(kind="directional", direction=(0.0, 0.0, 1.0), intensity=1.6),
    Light(kind="directional", direction=(0.6, 0.5, 1.0), intensity=0.8),
    Light(kind="directional", direction=(-0.6, 0.5, 1.0), intensity=0.8),
    Light(kind="directional", direction=(0.0, -0.7, 1.0), intensity=0.5),
)
AMBIENT = 0.1
_DEPTH_UNIT_M = 1e-3
"""Depth PNGs are uint16 millimetres."""
_MAX_FIT_SAMPLES = 100_000


def make_conf(conf: Mapping | None = None) -> dict:
    """``default_conf`` updated by ``conf``; unknown keys are refused."""
    conf = dict(conf or {})
    unknown = sorted(set(conf) - set(default_conf) - set(BACKENDS))
    if unknown:
        raise ValueError(
            f"templates: unknown option(s) {', '.join(unknown)} (known: {', '.join(default_conf)})"
        )
    out = {**default_conf, **conf}
    if out["crop_size"] % PATCH_SIZE:
        raise ValueError(f"templates: crop_size must be a multiple of {PATCH_SIZE}")
    return out


def backend_conf(conf: Mapping) -> dict:
    """The chosen backend's own options (``conf[<backend>]``, possibly empty)."""
    return dict(conf.get(conf["backend"]) or {})


def cad_model(name: str, mesh_path: str | Path, registry: str | Path | None = None) -> CadModel:
    """The registry entry ``name`` when it is this mesh, else the bare mesh named ``name``."""
    entry = load_registry(registry).get(name)
    if entry is not None and Path(entry.mesh_path).resolve() == Path(mesh_path).resolve():
        return entry
    return model_from_mesh(mesh_path, name)


def make_extractor(conf: Mapping) -> FeatureExtractor:
    return load_extractor(conf["backend"], backend_conf(conf))


def key_params(conf: Mapping, mesh_path: str | Path) -> dict:
    """Everything the template set depends on: parameters, the backend's, mesh bytes, code."""
    conf = make_conf(conf)
    params = {k: v for k, v in conf.items() if k not in BACKENDS}
    params["backend_conf"] = make_extractor(conf).describe_params()
    params["mesh_sha256"] = hashlib.sha256(Path(mesh_path).read_bytes()).hexdigest()
    params["version"] = TEMPLATES_VERSION
    return params


def template_key(conf: Mapping, mesh_path: str | Path) -> str:
    """Short hash naming the folder of the template set of ``conf`` for this mesh."""
    blob = json.dumps(key_params(conf, mesh_path), sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def viewsphere(n: int) -> np.ndarray:
    """(n, 3) unit vectors, evenly spread on the sphere (Fibonacci lattice, z from 1 to -1)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def look_at(direction: np.ndarray, distance: float) -> np.ndarray:
    """T_obj2cam of a camera at ``distance * direction`` looking at the object's origin.

    The image's up (-y) follows the object's +z where it can (+x when looking along z).
    """
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    z = -d
    up = np.array([0.0, 0.0, 1.0]) if abs(d[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = [0.0, 0.0, distance]
    return T


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rotation_to_z(d: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``d`` to +z."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(d, z)
    s, c = np.linalg.norm(axis), float(d @ z)
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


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
class Template:
    """One rendered template: crop RGB (S, S, 3) uint8, z-depth (S, S) m, mask, camera."""

    index: int
    viewpoint: int
    inplane: int
    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    K: np.ndarray
    T_obj2cam: np.ndarray


def render_templates(cad: CadModel, conf: Mapping, renderer: Renderer | None = None):
    """Yield the :class:`Template` s of ``conf`` (see ``default_conf``) one at a time."""
    conf = make_conf(conf)
    size = conf["crop_size"]
    mesh = cad.load_mesh()
    radius = 0.5 * cad.diameter_bop_m
    distance = conf["distance_diameters"] * cad.diameter_bop_m
    # A first, mask-only render frames the bounding sphere with 10% to spare; its outline
    # gives the box of every in-plane rotation of that viewpoint.
    f0 = 0.5 * size / (1.1 * np.tan(np.arcsin(min(radius / distance, 0.99))))
    K0 = np.array([[f0, 0, (size - 1) / 2], [0, f0, (size - 1) / 2], [0, 0, 1.0]])
    own = renderer is None
    r = Renderer(size, size) if own else renderer
    try:
        index = 0
        for v, direction in enumerate(viewsphere(conf["n_viewpoints"])):
            T_base = look_at(direction, distance)
            out = r.render([mesh], [T_base], K0, color=False)
            rays = pixel_rays(outline_pixels(out.masks[0]), K0)
            for k in range(conf["n_inplane"]):
                R_roll = rot_z(2.0 * np.pi * k / conf["n_inplane"])
                K, R_crop = crop_camera(rays @ R_roll.T, size, conf["crop_rel_pad"])
                T = np.eye(4)
                T[:3, :3] = R_crop @ R_roll
                T = T @ T_base
                o = r.render([mesh], [T], K, lights=LIGHTS, ambient=AMBIENT)
                mask = o.masks[0] & (o.depth > 0)
                yield Template(index, v, k, o.color, o.depth, mask, K, T)
                index += 1
    finally:
        if own:
            r.close()


@dataclass
class TemplateSet:
    """A loaded template set: per-patch descriptors (after PCA) with their template, crop pixel
    and object-frame 3D point, the PCA, the tf-idf index and each template's camera."""

    root: Path
    meta: dict
    descriptors: np.ndarray
    template_ids: np.ndarray
    points_2d: np.ndarray
    points_3d: np.ndarray
    pca: Pca
    tfidf: TfIdf
    K: np.ndarray
    T_obj2cam: np.ndarray

    @property
    def conf(self) -> dict:
        return self.meta["conf"]

    def load_mesh(self):
        """The CAD mesh the templates were rendered from (meters)."""
        import trimesh

        return trimesh.load(self.meta["mesh"], force="mesh", process=False)

    def template_rows(self, template_id: int) -> np.ndarray:
        """Indices of the descriptors of one template."""
        lo, hi = np.searchsorted(self.template_ids, [template_id, template_id + 1])
        return np.arange(lo, hi)


def _write_images(root: Path, t: Template) -> None:
    name = f"{t.index:06d}.png"
    png = [cv2.IMWRITE_PNG_COMPRESSION, 1]
    cv2.imwrite(str(root / "rgb" / name), cv2.cvtColor(t.rgb, cv2.COLOR_RGB2BGR), png)
    depth = np.clip(np.round(t.depth / _DEPTH_UNIT_M), 0, 65535).astype(np.uint16)
    cv2.imwrite(str(root / "depth" / name), depth, png)
    cv2.imwrite(str(root / "mask" / name), t.mask.astype(np.uint8) * 255, png)


def build_templates(
    cad: CadModel,
    conf: Mapping,
    out_dir: str | Path,
    extractor: FeatureExtractor | None = None,
    log: TextIO | None = None,
) -> Path:
    """Render, describe and index the templates of ``cad`` into ``out_dir``; returns it.

    Writes ``rgb/``, ``depth/`` (uint16 mm), ``mask/`` (one PNG per template id),
    ``features.npz`` (descriptors after PCA, template ids, crop pixels, 3D points),
    ``index.npz`` (PCA, visual words, idf, tf-idf per template) and, last, ``templates.json``
    (parameters, key, backend, per-template camera, timings). Progress goes to ``log``.
    """
    conf = make_conf(conf)
    out = Path(out_dir)
    for sub in ("rgb", "depth", "mask"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    extractor = extractor or make_extractor(conf)
    max_step = 0.02 * cad.diameter_bop_m
    batch, feats, ids, px, pts, cams, areas = [], [], [], [], [], [], []
    t0 = time.perf_counter()
    timing = {"describe_s": 0.0}

    def flush():
        t = time.perf_counter()
        maps = extractor.describe(
            np.stack([b.rgb for b in batch]), np.stack([b.mask for b in batch])
        )
        timing["describe_s"] += time.perf_counter() - t
        for b, fmap in zip(batch, maps, strict=True):
            p3, valid = patch_points(b.depth, b.mask, b.K, b.T_obj2cam, max_step)
            feats.append(fmap[valid].astype(np.float16))
            ids.append(np.full(int(valid.sum()), b.index, np.int32))
            px.append(patch_centres_px(b.rgb.shape[0])[valid].astype(np.float32))
            pts.append(p3[valid].astype(np.float32))
        batch.clear()

    for tpl in render_templates(cad, conf):
        _write_images(out, tpl)
        cams.append(
            {
                "id": tpl.index,
                "viewpoint": tpl.viewpoint,
                "inplane": tpl.inplane,
                "K": tpl.K,
                "T_obj2cam": tpl.T_obj2cam,
            }
        )
        areas.append(tpl.mask.sum() * (tpl.T_obj2cam[2, 3] / tpl.K[0, 0]) ** 2)
        batch.append(tpl)
        if len(batch) == 8:
            flush()
            if log and len(cams) % 112 == 0:
                print(f"{len(cams)} templates in {time.perf_counter() - t0:.0f} s", file=log)
    if batch:
        flush()
    timing["render_s"] = time.perf_counter() - t0 - timing["describe_s"]
    raw = np.concatenate(feats)
    template_ids = np.concatenate(ids)
    t = time.perf_counter()
    rng = np.random.default_rng(conf["seed"])
    sample = rng.choice(len(raw), min(len(raw), _MAX_FIT_SAMPLES), replace=False)
    pca = fit_pca(raw[sample].astype(np.float32), conf["pca_components"])
    desc = np.concatenate([pca.transform(raw[i : i + 65536]) for i in range(0, len(raw), 65536)])
    words = fit_vocabulary(desc, conf["n_words"], seed=conf["seed"])
    tfidf = build_tfidf(desc, template_ids, len(cams), words, conf["tfidf_k"])
    timing["index_s"] = time.perf_counter() - t
    if log:
        print(
            f"{len(cams)} templates, {len(desc)} patches, index in {timing['index_s']:.0f} s",
            file=log,
        )
    np.savez(
        out / "features.npz",
        descriptors=desc.astype(np.float16),
        template_ids=template_ids,
        points_2d=np.concatenate(px),
        points_3d=np.concatenate(pts),
    )
    np.savez(
        out / "index.npz",
        pca_mean=pca.mean,
        pca_components=pca.components,
        words=tfidf.words,
        idf=tfidf.idf,
        tfidf=tfidf.templates,
    )
    timing["total_s"] = time.perf_counter() - t0
    write_json(
        out / "templates.json",
        {
            "units": "m",
            "model": cad.name,
            "mesh": str(cad.mesh_path),
            "diameter_m": cad.diameter_bop_m,
            # Mean area the object covers, in m^2 at its range: turns a mask's size into a range.
            "mean_area_m2": float(np.mean(areas)),
            "key": template_key(conf, cad.mesh_path),
            "backend": conf["backend"],
            "backend_conf": extractor.describe_params(),
            "conf": conf,
            "n_templates": len(cams),
            "n_descriptors": int(len(desc)),
            "descriptor_dim": int(desc.shape[1]),
            "timing": {k: round(v, 3) for k, v in timing.items()},
            "templates": cams,
        },
    )
    return out


def load_templates(root: str | Path) -> TemplateSet:
    """Read a set written by :func:`build_templates`; FileNotFoundError if it is incomplete."""
    root = Path(root)
    if not (root / "templates.json").is_file():
        raise FileNotFoundError(f"{root}: no templates.json (not a finished template set)")
    meta = read_json(root / "templates.json")
    f = np.load(root / "features.npz")
    ix = np.load(root / "index.npz")
    cams = meta["templates"]
    return TemplateSet(
        root=root,
        meta=meta,
        descriptors=f["descriptors"].astype(np.float32),
        template_ids=f["template_ids"],
        points_2d=f["points_2d"],
        points_3d=f["points_3d"],
        pca=Pca(ix["pca_mean"], ix["pca_components"]),
        tfidf=TfIdf(ix["words"], ix["idf"], ix["tfidf"], int(meta["conf"]["tfidf_k"])),
        K=np.array([c["K"] for c in cams], float),
        T_obj2cam=np.array([c["T_obj2cam"] for c in cams], float),
    )


def ensure_templates(cad: CadModel, conf: Mapping, root: str | Path) -> tuple[Path, bool]:
    """The template set of ``cad`` and ``conf`` under ``root/<model>/<key>``, built if absent.

    Returns the folder and whether it was built now (False: an earlier set was reused).
    """
    folder = Path(root) / cad.name / template_key(conf, cad.mesh_path)
    if (folder / "templates.json").is_file():
        return folder, False
    return build_templates(cad, conf, folder), True


class TemplateRule:
    """Input functions of the templates and coarse_pose rules: one template set per CAD model
    of the configured dives, at ``<results>/templates/<model>/<key>``.

    Keys are computed once, when the DAG is built; so are the backend's checks (missing
    weights stop the run before any job starts, unless the set is already there).
    """

    def __init__(self, section: Mapping, results: str, dives: Mapping):
        self.section = make_conf(section)
        self.results = results
        self.dives = dives
        self.meshes: dict[str, str] = {}
        for dive in dives.values():
            for obj in dive.objects.values():
                mesh = str(obj.cad_path)
                if self.meshes.setdefault(obj.cad_model, mesh) != mesh:
                    raise ValueError(
                        f"CAD model name '{obj.cad_model}' stands for two meshes, "
                        f"{self.meshes[obj.cad_model]} and {mesh}; rename one of the files"
                    )
        self.keys = {m: template_key(self.section, p) for m, p in self.meshes.items()}
        missing = [m for m in self.meshes if not (Path(self._path(m)) / "templates.json").exists()]
        if missing:
            make_extractor(self.section).check()

    def _path(self, model: str) -> str:
        return f"{self.results}/templates/{model}/{self.keys[model]}"

    def mesh(self, w) -> str:
        """The mesh of the template set's CAD model (``{model}`` wildcard)."""
        return self.meshes[w.model]

    def folder(self, w) -> str:
        """The template set of the object's CAD model (``{dive}``, ``{object}`` wildcards)."""
        return self._path(self.dives[w.dive].objects[w.object].cad_model)
