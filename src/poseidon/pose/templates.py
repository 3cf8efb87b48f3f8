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
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import cv2
import numpy as np

from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, write_json
from poseidon.inputs.cad import CadModel, load_registry, model_from_mesh
from poseidon.pose.crops import patch_centres_px, patch_points
from poseidon.pose.features import BACKENDS, PATCH_SIZE, FeatureExtractor, load_extractor
from poseidon.pose.retrieval import Pca, TfIdf, build_tfidf, fit_pca, fit_vocabulary

if TYPE_CHECKING:
    from poseidon.pose.viewsphere import Template

TEMPLATES_VERSION = "2"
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
    # Feature backend (poseidon.pose.features); each backend's options sit under its own name.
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

_DEPTH_UNIT_M = 1e-3
"""Depth PNGs are uint16 millimetres."""
_MAX_FIT_SAMPLES = 100_000
MESH_COPY = "mesh.ply"
"""The set's own copy of the mesh it was rendered from (the key holds its bytes' hash)."""


def make_conf(conf: Mapping | None = None) -> dict:
    """``default_conf`` updated by ``conf``; unknown keys are refused (each backend's block is
    checked by the backend itself)."""
    conf = dict(conf or {})
    blocks = {name: conf.pop(name) for name in list(conf) if name in BACKENDS}
    out = {**merge_conf(default_conf, conf, "templates"), **blocks}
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
        """The CAD mesh the templates were rendered from (meters): the set's own copy, so a
        results folder that is moved or copied to another machine keeps working; sets built
        before the copy existed read the source file they name."""
        import trimesh

        own = self.root / MESH_COPY
        path = own if own.is_file() else self.meta["mesh"]
        return trimesh.load(path, force="mesh", process=False)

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

    from poseidon.pose.viewsphere import render_templates  # GL only where templates are built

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
    cad.load_mesh().export(out / MESH_COPY)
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
            "mesh_copy": MESH_COPY,
            "diameter_m": cad.diameter_bop_m,
            # Mean area the object covers, in m^2 at its range: turns a mask's size into a range.
            "mean_area_m2": float(np.mean(areas)),
            "key": template_key(conf, cad.mesh_path),
            "backend": conf["backend"],
            "backend_conf": extractor.describe_params(),
            "backend_info": extractor.info,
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


def run(*, mesh: Path, templates: Path, model: str, conf: Mapping, registry: str | None = None):
    """The templates stage: the template set of CAD model ``model`` (its ``mesh``; the
    registry entry of that name where it is this mesh) into ``templates``; returns it."""
    cad = cad_model(model, mesh, registry)
    return build_templates(cad, conf, templates, log=sys.stderr)
