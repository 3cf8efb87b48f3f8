"""The bop_export stage: a dive's poses in the BOP challenge format (Hodan et al. 2020), so
bop_toolkit's evaluation scripts can score them.

One dive is one BOP dataset; each object clip is one test scene (``scene_id`` = 1 + its index
in the dive's sorted object ids), each frame one image (``im_id`` = the frame stem as a number
where every stem of the clip is one, else its index in their sorted list), each CAD model of
the dive one BOP object (``obj_id`` = 1 + its index in the sorted model names). BOP's units:
millimetres for translations, models, symmetries and diameters; pixels for K.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from poseidon.core.config import merge_conf
from poseidon.core.io import read_json, write_json
from poseidon.evaluate.bop import floor_mesh
from poseidon.evaluate.evaluate import image_size
from poseidon.inputs.cad import CadModel, cad_for

MM = 1000.0
"""Millimetres per metre."""
SPLIT = "test"
CSV_HEADER = "scene_id,im_id,obj_id,score,R,t,time"
FLOOR_HALF_EXTENT_M = 10.0
"""Half side of the seafloor square that hides buried parts in scene_gt_info (as VSD's)."""

default_conf = {"enabled": True, "method": "poseidon"}


def dataset_name(dive: str) -> str:
    """The BOP dataset name of a dive: its letters and digits, lower case (BOP's file names
    METHOD_DATASET-SPLIT.csv leave no room for ``_``, ``-`` or ``.``)."""
    name = re.sub(r"[^a-z0-9]", "", dive.lower())
    if not name:
        raise ValueError(f"dive name {dive!r} has no letters or digits for a BOP dataset name")
    return name


def result_files(dive: str, method: str) -> tuple[str, str]:
    """File names of the final and of the monocular top-1 results of a dive."""
    if not re.fullmatch(r"[A-Za-z0-9]+", method):
        raise ValueError(f"export.bop.method {method!r}: letters and digits only")
    ds = dataset_name(dive)
    return f"{method}_{ds}-{SPLIT}.csv", f"{method}mono_{ds}-{SPLIT}.csv"


def image_ids(stems) -> dict[str, int]:
    """stem -> BOP im_id: the stem as a number where all are distinct numbers, else its rank."""
    stems = sorted(set(stems))
    if all(s.isdigit() for s in stems) and len({int(s) for s in stems}) == len(stems):
        return {s: int(s) for s in stems}
    return {s: i for i, s in enumerate(stems)}


def _plain(values) -> list:
    return [float(v) for v in np.asarray(values, dtype=float).ravel()]


def bop_symmetries(symmetries: dict) -> dict:
    """poseidon's symmetries (meters) in models_info form: offsets and translations in mm."""
    out = {}
    cont = symmetries.get("symmetries_continuous") or []
    if cont:
        out["symmetries_continuous"] = [
            {"axis": _plain(s["axis"]), "offset": _plain(np.asarray(s["offset"]) * MM)}
            for s in cont
        ]
    disc = symmetries.get("symmetries_discrete") or []
    if disc:
        out["symmetries_discrete"] = []
        for s in disc:
            T = np.array(s, dtype=float).reshape(4, 4)
            T[:3, 3] *= MM
            out["symmetries_discrete"].append(_plain(T))
    return out


def model_info(cad: CadModel) -> dict:
    """models_info.json's entry of a CAD model: diameter, 3D box and symmetries, in mm."""
    v = np.asarray(cad.load_mesh().vertices, dtype=float) * MM
    lo, size = v.min(axis=0), np.ptp(v, axis=0)
    info = {"diameter": cad.diameter_bop_m * MM}
    for axis, a, s in zip("xyz", lo, size, strict=True):
        info[f"min_{axis}"], info[f"size_{axis}"] = float(a), float(s)
    return {**info, **bop_symmetries(cad.symmetries)}


def _numbers(values) -> str:
    return " ".join(repr(float(x)) for x in np.asarray(values, dtype=float).ravel())


def csv_row(scene_id: int, im_id: int, obj_id: int, score, R, t_m, time_s) -> str:
    """One BOP results line: R row-major, t in mm (``t_m`` in meters), time in seconds."""
    return (
        f"{scene_id},{im_id},{obj_id},{float(score)!r},{_numbers(R)},"
        f"{_numbers(np.asarray(t_m, dtype=float) * MM)},{float(time_s)!r}"
    )


def _bbox(mask: np.ndarray) -> list[int]:
    """[x, y, width, height] of a mask's pixels, width and height as max - min (bop_toolkit's
    calc_2d_bbox); -1s where it is empty (as BOP)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(np.ptp(xs)), int(np.ptp(ys))]


def gt_info(renderer, mesh, T_gt: np.ndarray, T_floor2cam, K: np.ndarray) -> dict:
    """scene_gt_info.json's entry of a labelled pose: the model's silhouette alone and what
    of it the seafloor (where labelled) leaves visible; the rendered scene is the depth, so
    every silhouette pixel has a valid depth."""
    whole = renderer.render([mesh], [T_gt], K, color=False).masks[0]
    visib = whole
    if T_floor2cam is not None:
        floor = floor_mesh(T_floor2cam, T_gt, FLOOR_HALF_EXTENT_M)
        visib = renderer.render([mesh, floor], [T_gt, T_floor2cam], K, color=False).masks[0]
    n_all, n_visib = int(whole.sum()), int(visib.sum())
    return {
        "bbox_obj": _bbox(whole),
        "bbox_visib": _bbox(visib),
        "px_count_all": n_all,
        "px_count_valid": n_all,
        "px_count_visib": n_visib,
        "visib_fract": n_visib / n_all if n_all else 0.0,
    }


def _matrix(K) -> list[float]:
    return _plain(np.asarray(K, dtype=float).reshape(3, 3))


def _scene_camera(ids: dict, gt: dict | None, cams: dict) -> dict:
    """cam_K per image: gt.json's K where labelled (what the scores project with), else the
    undistorted frame's pinhole K from cameras.json."""
    out = {}
    for stem, im_id in ids.items():
        K = gt["K"] if gt is not None else cams.get("frames", {}).get(stem, {}).get("K")
        if K is not None:
            out[str(im_id)] = {"cam_K": _matrix(K), "depth_scale": 1.0}
    return out


def _final_score(burial: dict) -> float:
    """The final poses' score: the object's confidence (0 without a burial estimate)."""
    c = burial.get("confidence")
    return float(c) if isinstance(c, int | float) else 0.0


def _labels(scene_id, obj_id, ids, gt, cams, cad, renderer_for) -> tuple[dict, dict, list]:
    """scene_gt.json, scene_gt_info.json and the test targets of one labelled scene."""
    scene_gt, scene_info, targets = {}, {}, []
    K = np.asarray(gt["K"], dtype=float)
    renderer, mesh = renderer_for(*image_size(gt, cams)), cad.load_mesh()
    for stem, entry in sorted(gt["frames"].items()):
        T = np.asarray(entry["T_obj2cam"], dtype=float)
        im = ids[stem]
        scene_gt[str(im)] = [
            {"cam_R_m2c": _plain(T[:3, :3]), "cam_t_m2c": _plain(T[:3, 3] * MM), "obj_id": obj_id}
        ]
        T_floor = entry.get("T_floor2cam")
        T_floor = None if T_floor is None else np.asarray(T_floor, dtype=float)
        scene_info[str(im)] = [gt_info(renderer, mesh, T, T_floor, K)]
        targets.append({"im_id": im, "inst_count": 1, "obj_id": obj_id, "scene_id": scene_id})
    return scene_gt, scene_info, targets


def run(
    *,
    pose: list[str],
    hypotheses: list[str],
    cameras: list[str],
    burial: list[str],
    bop: Path,
    objects: list[str],
    labelled: dict[str, str],
    cads: dict[str, dict],
    dive: str,
    conf: dict | None = None,
) -> dict:
    """The bop_export stage: the dive's final poses (``pose``, scored by ``burial``'s
    confidence) and monocular top-1 ``hypotheses`` of each of ``objects`` (the per-object
    files in that order) as BOP results, with the models and, for the ``labelled`` objects
    (object id -> gt.json), the labels, into the folder ``bop``; returns the id mapping."""
    from poseidon.geometry.render import Renderer

    conf = merge_conf(default_conf, conf, "export.bop")
    final_name, mono_name = result_files(dive, conf["method"])
    bop = Path(bop)
    ds = bop / dataset_name(dive)
    models = {name: cad_for(ref) for name, ref in cads.items()}
    names = sorted({m.name for m in models.values()})
    obj_ids = {name: i + 1 for i, name in enumerate(names)}
    by_name = {m.name: m for m in models.values()}
    for folder in ("models", "models_eval"):
        (ds / folder).mkdir(parents=True, exist_ok=True)
        for name, obj_id in obj_ids.items():
            mesh = by_name[name].load_mesh()
            mesh.apply_scale(MM)
            mesh.export(ds / folder / f"obj_{obj_id:06d}.ply", encoding="ascii", vertex_normal=True)
        write_json(
            ds / folder / "models_info.json",
            {str(obj_ids[n]): model_info(by_name[n]) for n in names},
        )

    renderers: dict[tuple[int, int], Renderer] = {}

    def renderer_for(width: int, height: int) -> Renderer:
        if (width, height) not in renderers:
            renderers[(width, height)] = Renderer(width, height)
        return renderers[(width, height)]

    final, mono, targets = [CSV_HEADER], [CSV_HEADER], []
    mapping = {
        "dive": dive,
        "dataset": ds.name,
        "split": SPLIT,
        "units": "mm",
        "results": {"final": final_name, "monocular_top1": mono_name},
        "obj_ids": obj_ids,
        "scenes": {},
    }
    files = zip(objects, pose, hypotheses, cameras, burial, strict=True)
    for index, (oid, pose_p, hyp_p, cam_p, bur_p) in enumerate(files):
        scene_id, cad = index + 1, models[oid]
        obj_id = obj_ids[cad.name]
        p, h, cams, b = (read_json(x) for x in (pose_p, hyp_p, cam_p, bur_p))
        gt = read_json(labelled[oid]) if oid in labelled else None
        posed = p.get("frames", {}) if p.get("status") == "ok" else {}
        hyps = {s: f[0] for s, f in h.get("frames", {}).items() if f}
        ids = image_ids([*posed, *hyps, *(gt or {}).get("frames", {})])
        for stem in sorted(posed, key=ids.get):
            T = np.asarray(posed[stem]["T_obj2cam"], dtype=float)
            final.append(
                csv_row(scene_id, ids[stem], obj_id, _final_score(b), T[:3, :3], T[:3, 3], -1)
            )
        spf = h.get("seconds_per_frame")
        for stem in sorted(hyps, key=ids.get):
            top = hyps[stem]
            time_s = spf if isinstance(spf, int | float) else -1
            mono.append(
                csv_row(scene_id, ids[stem], obj_id, top["score"], top["R"], top["t"], time_s)
            )
        scene = ds / SPLIT / f"{scene_id:06d}"
        scene.mkdir(parents=True, exist_ok=True)
        write_json(scene / "scene_camera.json", _scene_camera(ids, gt, cams))
        if gt is not None:
            scene_gt, scene_info, tg = _labels(scene_id, obj_id, ids, gt, cams, cad, renderer_for)
            write_json(scene / "scene_gt.json", scene_gt)
            write_json(scene / "scene_gt_info.json", scene_info)
            targets += tg
        any_frame = next(iter(cams.get("frames", {}).values()), {})
        width, height = (
            image_size(gt, cams)
            if gt is not None
            else (any_frame.get("width"), any_frame.get("height"))
        )
        mapping["scenes"][str(scene_id)] = {
            "object_id": oid,
            "cad_model": cad.name,
            "obj_id": obj_id,
            "labelled": gt is not None,
            "width": width,
            "height": height,
            "images": {str(i): s for s, i in sorted(ids.items(), key=lambda x: x[1])},
        }
    for r in renderers.values():
        r.close()
    (bop / final_name).write_text("\n".join(final) + "\n")
    (bop / mono_name).write_text("\n".join(mono) + "\n")
    write_json(ds / "test_targets_bop19.json", targets)
    write_json(ds / "poseidon_ids.json", mapping)
    return mapping
